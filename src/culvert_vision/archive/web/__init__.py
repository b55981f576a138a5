"""The archive's web app, and only the web: :mod:`.app` (the app, its error mapping),
:mod:`.deps` (who may call a route, as dependencies on the routers), :mod:`.schemas` (the JSON
bodies and replies), one router per area (:mod:`.routes_pages`, :mod:`.routes_live`,
:mod:`.routes_api`, :mod:`.routes_docs`, :mod:`.routes_push`, :mod:`.routes_admin`) and what
the pages render (:mod:`.pages`, :mod:`.live`, the templates). The logic they call is in
:mod:`culvert_vision.archive.services`."""
