"""The composition root: configuration in, a wired mission out. See ``app/README.md``.

- :mod:`~culvert_vision.app.launch`: ``LaunchOptions`` (what ``inspect`` takes),
  ``build_mission``, ``start``, ``resume``, ``replay``.
- :mod:`~culvert_vision.app.vlm`: the VLM backend registry (``make_proposer``,
  ``make_assessor``).
- :mod:`~culvert_vision.app.devices`: the device-backend registry (``DEVICE_BACKENDS``,
  ``BuildContext``, ``build_robot``); :mod:`~culvert_vision.app.profile`: robot profiles.
- :mod:`~culvert_vision.app.preflight`: the checks before the robot moves.

Nothing is imported here: importing ``culvert_vision.app.vlm`` stays light.
"""
