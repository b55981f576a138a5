"""The rig study: planner/gimbal co-design. Sweeps rig designs (gimbal mount, pan and tilt
limits, camera-2 lens and sensor, camera-1 field of view, settle time, speed) over culvert
diameters and generated scenes, measures each with the real planner and the simulator's
timing, and writes the table, the Pareto fronts and the best design for a target
(``culvert-vision rig study CONFIG --out DIR``)."""
