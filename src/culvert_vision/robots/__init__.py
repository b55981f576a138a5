"""Robot backends that are not ROS (Boston Dynamics' Spot SDK, ...), and the safety clamps and
pre-flight checks they share, as pure functions (:mod:`culvert_vision.robots.safety`).

Backends import their SDKs where they are used, so ``import culvert_vision.robots`` is cheap
and a missing extra gives a message naming it.
"""
