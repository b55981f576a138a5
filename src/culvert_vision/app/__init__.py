"""The composition root: configuration in, a wired mission out. See ``app/README.md``.

- :mod:`~culvert_vision.app.options`: ``LaunchOptions`` (what ``inspect`` takes), grouped as
  robot, VLM, mission and output, validated when made.
- :mod:`~culvert_vision.app.launch`: ``build_mission``, ``start``, ``resume``, ``replay``.
- :mod:`~culvert_vision.app.vlm`: the VLM backend registry (``make_proposer``,
  ``make_assessor``).
- :mod:`~culvert_vision.app.devices`: the device-backend registry (``DEVICE_BACKENDS``,
  ``BuildContext``, ``build_robot``), one :class:`~culvert_vision.app.registry.DeviceBackend`
  entry per backend; :mod:`~culvert_vision.app.profile`: robot profiles.
- :mod:`~culvert_vision.app.preflight`: the checks before the robot moves.

Nothing is imported here: importing ``culvert_vision.app.vlm`` stays light.
"""
