"""The rim of a revisit: the runner's two compute steps that read the earlier run folder
(its camera-1 frames for the registration, its close-ups for the checks). The decisions are
the pure functions of :mod:`culvert_vision.mission.revisit`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.imreg import align_closeups
from culvert_vision.mission import analysis, revisit
from culvert_vision.mission.controller import (
    CheckKnown,
    KnownChecked,
    Register,
    Registered,
)
from culvert_vision.mission.records import FitRecord
from culvert_vision.runfolder import Entry, read_png

if TYPE_CHECKING:
    from culvert_vision.mission.runner import MissionRunner

#: Least correlation of a new close-up with the earlier one for the wall to be the same
#: patch (found where expected); below it the defect is looked for around its patch.
FOUND_MIN_SCORE = 0.3
#: Farthest a reference frame may be from this run's frame (m) to register against it.
MAX_FRAME_GAP_M = 1.5


def perform(runner: MissionRunner, a: Register | CheckKnown) -> tuple[Any, str]:
    """The event (and its journal type) of a revisit's compute action."""
    if isinstance(a, Register):
        return register(runner, a.waypoint), Entry.REGISTRATION
    return check(runner, a.roi_id, a.stop_id), Entry.KNOWN_CHECK


def _plan(runner: MissionRunner) -> revisit.RevisitPlan:
    plan = runner.config.revisit
    if plan is None:
        raise RuntimeError("a revisit action in a mission that is no revisit: a bug")
    return plan


def register(runner: MissionRunner, k: int) -> Registered:
    """Waypoint k's frame against the earlier frame nearest it, folded into the fit."""
    plan = _plan(runner)
    frame = runner._frame(k)
    prev = revisit.current_registration(runner.state, k - 1)
    obs = list(prev.observations)
    ref = min(plan.frames, key=lambda f: abs(f.x_m - frame.x_m), default=None)
    if ref is not None and abs(ref.x_m - frame.x_m) <= MAX_FRAME_GAP_M:
        c = runner.config
        nominal = FitRecord(
            k, c.nominal_radius_m, c.nominal_center_y_m, c.nominal_center_z_m, "nominal"
        )
        fit = analysis.fit_section(frame, runner.rig, k, nominal, c.seed)
        circle = CulvertCircle(fit.radius_m, fit.center_y_m, fit.center_z_m)
        cam = runner.rig.camera1
        ref_cam = (
            cam
            if (cam.width, cam.height) == (ref.width, ref.height)
            else cam.scaled(ref.width, ref.height)
        )
        ref_rgb = read_png(Path(plan.source) / ref.path)
        ref_circle = CulvertCircle(ref.radius_m, ref.center_y_m, ref.center_z_m)
        o = revisit.register_frames(
            k,
            float(frame.x_m),
            (ref_rgb, ref_cam, np.asarray(ref.T_S_C1), ref_circle),
            (frame.rgb, frame.camera, np.asarray(frame.T_S_C1), circle),
            length_m=runner.config.length_m,
        )
        obs.append(o)
    return Registered(revisit.fit_registration(k, obs))


def check(runner: MissionRunner, rid: str, sid: str) -> KnownChecked:
    """The new close-up aligned to the earlier one: found where expected, or not."""
    plan = _plan(runner)
    kd = next(k for k in plan.known if k.roi_id == rid)
    after = runner._closeup(sid).rgb
    if kd.closeup is None:
        note = "no earlier close-up to compare with: taken as found"
        return KnownChecked(revisit.KnownCheck(rid, sid, True, (0.0, 0.0), 0.0, note))
    before = read_png(Path(plan.source) / kd.closeup)
    if before.shape != after.shape:
        note = f"earlier close-up is {before.shape[1]}x{before.shape[0]}: not compared"
        return KnownChecked(revisit.KnownCheck(rid, sid, True, (0.0, 0.0), 0.0, note))
    du, dv, score = align_closeups(before, after)
    found = score >= FOUND_MIN_SCORE
    note = "" if found else f"wall does not match the earlier close-up (correlation {score:.2f})"
    return KnownChecked(revisit.KnownCheck(rid, sid, found, (du, dv), score, note))
