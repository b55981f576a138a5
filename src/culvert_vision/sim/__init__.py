"""Simulated culvert: scenes with ground-truth defects, a renderer of the robot's two cameras,
a simulated robot on a simulated clock, and the sim-oracle test double (``sim.oracle``).

    from culvert_vision.sim import load_scene, make_sim_robot
    scene = load_scene("culvert-110")
    robot = make_sim_robot(scene, load_rig(), seed=0)
"""

from culvert_vision.sim.render import LightState, RenderResult, SceneRenderer
from culvert_vision.sim.robot import SimClock, SimOptions, make_sim_robot
from culvert_vision.sim.scene import (
    DEFECT_KINDS,
    KIND_PHRASES,
    Defect,
    DefectKind,
    Scene,
    SceneConfig,
    generate_scene,
    generate_scene_config,
    list_scenes,
    load_scene,
    scene_from_config,
    scene_truth,
)

__all__ = [
    "DEFECT_KINDS",
    "KIND_PHRASES",
    "Defect",
    "DefectKind",
    "LightState",
    "RenderResult",
    "Scene",
    "SceneConfig",
    "SceneRenderer",
    "SimClock",
    "SimOptions",
    "generate_scene",
    "generate_scene_config",
    "list_scenes",
    "load_scene",
    "make_sim_robot",
    "scene_from_config",
    "scene_truth",
]
