"""The HTTP backends of the VLM layer (:mod:`~culvert_vision.vlm.backends.openai_api`:
``openai`` and ``openai-compatible``). The registry of every ``--vlm`` backend (these, the
offline proposer, the ``sim-oracle`` and ``replay``) is the composition root's:
:mod:`culvert_vision.app.vlm` (``make_proposer``, ``make_assessor``)."""
