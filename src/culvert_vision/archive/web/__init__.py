"""The archive's web app: accounts and roles, pages from Jinja2 templates (the run report's),
the JSON API and the server side of ``archive push`` (:mod:`.app`, :mod:`.auth`,
:mod:`.pages`, :mod:`.reviews`, :mod:`.live`, :mod:`.pushserver`)."""
