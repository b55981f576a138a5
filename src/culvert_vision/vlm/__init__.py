"""The language in the loop: prompts, schemas, backends and the parsing and repair of answers.

- :mod:`~culvert_vision.vlm.backends.openai_api`: ``openai`` (Responses API, GPT-5) and
  ``openai-compatible`` (vLLM, Ollama, llama.cpp server, LM Studio). Every ``--vlm`` backend
  (these, ``offline``, ``sim-oracle``, ``replay``) is made through the registry of the
  composition root, :func:`culvert_vision.app.vlm.make_proposer` / ``make_assessor``.
  Proposers and assessors never raise for a bad answer: a typed
  :class:`~culvert_vision.core.ports.VlmFailure` comes back instead.
- :mod:`~culvert_vision.vlm.prompts`: versioned prompt files (``proposal-paper``,
  ``proposal-v1``, ``assessment-v1``); :mod:`~culvert_vision.vlm.schemas`: the answers as
  pydantic models and strict JSON schemas.
- :mod:`~culvert_vision.vlm.parsing`: every common box format (0-1, 0-100, Qwen2.5-VL pixels,
  Qwen3-VL and Gemini 0-1000, Moondream, PaliGemma ``<loc>`` tokens, Florence-2) to [0, 1]
  x first, with each repair recorded; :mod:`~culvert_vision.vlm.images`: the Qwen2.5-VL
  resize and data URLs.
- :mod:`~culvert_vision.vlm.fake_server`: a scripted OpenAI-compatible server on 127.0.0.1,
  the test double for the HTTP backends.
"""
