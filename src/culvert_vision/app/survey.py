"""A close-up survey of a scene's defects, written as a run folder: camera-2 aimed at the centre
of every wall defect from the nearest feasible pose, one close-up each, and one confirmed
finding per defect placed exactly on its extent. No proposer, planner or VLM is involved, so
the run isolates measurement and condition coding from detection (``culvert-vision evaluate``
reads it like any sim run).

``crop_px`` renders only a square of that many pixels around camera-2's optical axis (same
focal length, so the same millimetres per pixel: fast tests of crack widths); ``scale``
shrinks the whole sensor (coarser pixels: quick tests of region sizes); a crop wins over
the scale for the kinds it applies to."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import format_clock
from culvert_vision.geometry.rig import Rig
from culvert_vision.sim.aim import view_defect
from culvert_vision.sim.render import LightState, SceneRenderer
from culvert_vision.sim.scene import INVERT_KINDS, KIND_PHRASES, Scene, scene_truth


def _camera(rig: Rig, crop_px: int | None, scale: float) -> PinholeCamera:
    cam = rig.camera2
    if crop_px:  # full resolution, fewer pixels
        n = int(crop_px)
        return PinholeCamera(n, n, cam.fx, cam.fy, n / 2, n / 2)
    if scale != 1.0:
        cam = cam.scaled(max(8, round(cam.width * scale)), max(8, round(cam.height * scale)))
    return cam


def write_closeup_survey(
    scene: Scene,
    run_dir: str | Path,
    *,
    rig: Rig | None = None,
    seed: int = 0,
    crop_px: int | None = None,
    crop_px_by_kind: dict[str, int] | None = None,
    scale: float = 1.0,
    v2: bool = False,
    defects: list[str] | None = None,
) -> Path:
    """Write the survey run folder (``findings.json``, ``truth.json``, ``mission.json``,
    ``journal.jsonl`` with the culvert as fitted, ``closeups/`` with their truth masks).
    ``v2`` writes the kind and observations as a v2 assessment would (from the truth);
    otherwise findings carry only text (the keyword fallback decides the kind)."""
    from culvert_vision.config.rig import load_rig

    rig = rig or load_rig()
    run = Path(run_dir)
    (run / "closeups").mkdir(parents=True, exist_ok=True)
    renderer = SceneRenderer(scene, seed)
    findings: list[dict[str, Any]] = []
    for i, d in enumerate(scene.defects):
        if d.kind in INVERT_KINDS or (defects is not None and d.id not in defects):
            continue
        cam = _camera(rig, (crop_px_by_kind or {}).get(d.kind, crop_px), scale)
        name = f"S{i + 1:02d}-{d.id}"
        pan, tilt, x = _write_closeup(run, name, scene, renderer, rig, cam, d)
        findings.append(_survey_finding(d, name, cam, pan, tilt, x, v2=v2))
    _write_survey_folder(run, scene, rig, findings)
    return run


def _write_closeup(
    run: Path,
    name: str,
    scene: Scene,
    renderer: SceneRenderer,
    rig: Rig,
    cam: PinholeCamera,
    d: Any,
) -> tuple[float, float, float]:
    """Camera-2 aimed at defect ``d`` from its nearest feasible pose: the close-up and its
    truth mask under ``closeups/``; the pose (pan, tilt in rad, x in m)."""
    from PIL import Image

    from culvert_vision.runfolder.images import truth_bytes
    from culvert_vision.sim.robot import FLOOD_G

    pan, tilt, x = view_defect(rig, scene, d)
    T = rig.T_S_C2(pan, tilt, x)
    res = renderer.render(
        cam, T, lights=LightState(True, 1.0), flood_S=FLOOD_G + np.array([x, 0.0, 0.0]),
        inspection_S=T[:3, 3], inspection_dir_S=T[:3, 2], noise_key=("survey", d.id),
    )  # fmt: skip
    Image.fromarray(res.rgb).save(run / "closeups" / f"{name}.png")
    truth = {
        "defect_mask": res.mask,
        "defect_ids": [df.id for df in scene.defects],
        "scene": scene.name,
        "x_true_m": x,
    }
    (run / "closeups" / f"{name}.truth.npz").write_bytes(truth_bytes(truth))
    return pan, tilt, x


def _survey_finding(
    d: Any, name: str, cam: PinholeCamera, pan: float, tilt: float, x: float, *, v2: bool
) -> dict[str, Any]:
    """The confirmed finding of defect ``d``, placed exactly on its extent, with its one
    close-up (and, ``v2``, the kind and observations a v2 assessment would give)."""
    phrase = KIND_PHRASES[d.kind]
    f: dict[str, Any] = {
        "id": f"F-{d.id}",
        "x_m": d.x_center_m,
        "clock": d.clock_center,
        "clock_label": format_clock(d.clock_center),
        "label": "Confirmed",
        "description": f"{phrase} seen in the close-up",
        "waypoint": 0,
        "box": [0.4, 0.4, 0.6, 0.6],
        "rationale": phrase,
        "extent": {
            "x_min_m": d.x_min_m,
            "x_max_m": d.x_max_m,
            "angle_start_rad": d.angle_start_rad,
            "angle_end_rad": d.angle_end_rad,
        },
        "closeups": [
            {
                "path": f"closeups/{name}.png",
                "pan_deg": math.degrees(pan),
                "tilt_deg": math.degrees(tilt),
                "x_m": x,
                "camera": {
                    "width": cam.width,
                    "height": cam.height,
                    "fx": cam.fx,
                    "fy": cam.fy,
                    "cx": cam.cx,
                    "cy": cam.cy,
                },
            }
        ],
    }
    if v2:
        f["condition_observations"] = {"kind": d.kind, "observations": list(d.observations)}
    return f


def _write_survey_folder(run: Path, scene: Scene, rig: Rig, findings: list[dict[str, Any]]) -> None:
    """mission.json, journal.jsonl (the culvert as fitted: the scene's), truth.json and
    findings.json of a completed survey."""
    from culvert_vision.runfolder.rig import rig_to_json

    c = scene.circle_S
    mission = {
        "schema": "culvert-vision/mission/1",
        "mission_id": run.name,
        "scene": scene.name,
        "kind": "closeup-survey",
        "rig": rig_to_json(rig),
    }
    fit = {
        "type": "fusion",
        "event": {
            "waypoint": 0,
            "fit": {
                "waypoint": 0,
                "radius_m": c.radius_m,
                "center_y_m": c.center_y_m,
                "center_z_m": c.center_z_m,
                "source": "survey: the scene's culvert",
            },
        },
    }
    doc = {
        "schema": "culvert-vision/findings/1",
        "mission_id": run.name,
        "scene": scene.name,
        "findings": findings,
        "summary": {"status": "completed", "length_covered_m": scene.length_m},
    }
    # a whole survey: its journal ends as every finished mission's does (runfolder.integrity)
    end = {"seq": 2, "type": "mission_end", "t_sim_s": 0.0, "status": "completed"}
    journal = json.dumps(fit) + "\n" + json.dumps(end) + "\n"
    (run / "journal.jsonl").write_text(journal, encoding="utf-8")
    (run / "mission.json").write_text(json.dumps(mission, indent=1), encoding="utf-8")
    (run / "truth.json").write_text(json.dumps(scene_truth(scene), indent=1), encoding="utf-8")
    (run / "findings.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
