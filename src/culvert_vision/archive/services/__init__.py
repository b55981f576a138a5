"""The archive's services: what the web app, the CLI and ``archive gc`` share, with no web in
it (no request, no response, no FastAPI).

- :mod:`.accounts`: passwords, sessions, CSRF tokens, robot tokens, the sign-in throttle;
- :mod:`.admin`: the audited account and token changes an admin makes;
- :mod:`.reviews`: reviews of findings and scenes, and the reviewer metrics (RAR, CC, DDS);
- :mod:`.staging`: the server side of ``archive push`` (a manifest, verified files, staging);
- :mod:`.imports`: a push's answer to its manifest, and its import once every file arrived.

They raise :class:`~culvert_vision.archive.errors.ArchiveError` and its subclasses; the web
layer maps those (and only those) to HTTP statuses.
"""
