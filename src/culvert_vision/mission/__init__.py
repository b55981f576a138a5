"""The mission: hardware interfaces, the behaviour controller and its rim. The run folder it
writes (journal, atomic files, ``mission.json``, ``findings.json``) is
:mod:`culvert_vision.runfolder`.

- :mod:`~culvert_vision.mission.hardware`: device protocols (base, pan-tilt, cameras, lights,
  clock) that the simulator, ROS 2 and a Spot adapter implement.
- :mod:`~culvert_vision.mission.controller`: the finite-state machine, pure
  ``step(state, event) -> (state, actions)``; :mod:`~culvert_vision.mission.records` its data.
- :mod:`~culvert_vision.mission.analysis`: culvert fit, ROI placement and planning (pure).
- :mod:`~culvert_vision.mission.runner`: the rim that performs the actions and journals them.
- :mod:`~culvert_vision.mission.replay`: recorded answers as a proposer and an assessor.
- :mod:`~culvert_vision.mission.testing`: scripted robot devices, fault injection, proposers and
  assessors, shipped for users to script a mission against (the tests' own doubles live in
  ``tests/``).

Nothing is imported here, so ``import culvert_vision.mission.hardware`` stays light.
"""
