"""Synthetic run folders for the tests of the report, the history and the archive (no
simulator, no mission): ``from synthetic_runs import write_synthetic_run`` in any test folder
(``tests/`` is on pytest's ``pythonpath``). Written through :mod:`culvert_vision.runfolder`,
so they follow the format (``findings.json`` is validated as it is written).

:func:`write_synthetic_run` writes a folder that follows the run-folder contract
(``mission.json``, ``journal.jsonl``, ``frames/*.png``, ``closeups/*.png``, ``truth.json``,
``findings.json``) from a seeded generator, with a known error model: each real defect is
missed with probability ``miss_rate``; ``false_alarm_rate`` false alarms per real defect on
average (Binomial over the defects) are placed on clean wall; each assessment label is flipped
with probability ``assessment_error_rate``. So tests can check that the evaluation measures the
rates that were injected. Pure helpers (:func:`synthetic_truth`, :func:`simulate_findings`) do
the drawing; only :func:`write_synthetic_run` touches files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from culvert_vision.config.rig import load_rig
from culvert_vision.geometry.culvert import CulvertCircle, format_clock, wall_point
from culvert_vision.runfolder import (
    FINDINGS_SCHEMA,
    RunLayout,
    atomic_write_json,
    atomic_write_text,
    png_bytes,
    rig_to_json,
    truth_bytes,
    write_findings,
    write_mission,
    write_new,
)

TWO_PI = 2.0 * math.pi

#: Text a VLM might write per kind (rationale, assessment description); each names its kind.
KIND_TEXT: dict[str, tuple[str, str]] = {
    "rust": (
        "Orange-brown rust staining along several corrugation crests; possible section loss.",
        "Rust staining on corrugation crests, surface only, no perforation visible.",
    ),
    "corrosion": (
        "Corrosion with flaking metal near the invert line, darker than the surrounding pipe.",
        "Corrosion with pitting over a hand-sized area; metal thickness not measurable.",
    ),
    "crack": (
        "Crack pattern radiating from the throat of the concrete section.",
        "Cracking, concentrated, widths up to about 1 mm; no displacement.",
    ),
    "spall": (
        "Spalling near the throat: a rough recessed patch with loose edges.",
        "Spall about 0.2 m across with exposed aggregate, no rebar visible.",
    ),
    "seepage": (
        "Dark wet staining below a joint suggests seepage through the wall.",
        "Seepage: active wet staining and drip marks below the joint.",
    ),
    "efflorescence": (
        "White efflorescence deposits near the crown.",
        "Efflorescence and mineral scaling, crusty white deposits, dry.",
    ),
    "joint": (
        "Rough joint between the older section and the extension; the edges look offset.",
        "Joint offset of a few centimetres with rough edges; no soil visible.",
    ),
    "debris": (
        "Debris and ice accumulated on the invert in the standing water.",
        "Debris on the invert: branches and silt; no blockage of the flow.",
    ),
    "deformation": (
        "Deformation of the pipe wall: a flattened region of the curve.",
        "Deformation: local dent in the wall with buckled corrugations.",
    ),
}
#: A rationale that would run script if a report put it into HTML unescaped.
HOSTILE_RATIONALE = (
    "<script>document.title='pwned'</script>"
    "<img src=x onerror=\"document.body.setAttribute('data-pwned','1')\"> rust & \"quotes\""
)
FALSE_ALARM_TEXT = (
    "Irregular texture that might be surface damage under the flood light.",
    "Lighting artefact and a wet sheen on a sound wall; no defect.",
)


@dataclass(frozen=True)
class ErrorModel:
    """Injected error rates of a synthetic run (see the module docstring)."""

    miss_rate: float = 0.0
    false_alarm_rate: float = 0.0
    jitter_m: float = 0.0
    assessment_error_rate: float = 0.0


def synthetic_truth(
    rng: np.random.Generator,
    *,
    n_defects: int = 6,
    length_m: float = 30.0,
    radius_m: float = 0.6,
    kinds: Sequence[str] | None = None,
    scene: str = "synthetic",
) -> dict[str, Any]:
    """A ``truth.json`` document: defects on a cylinder, spaced along x so none overlap.

    Defects wrap past the crown sometimes (start near 2 pi), to exercise the angle wrap."""
    kinds = list(kinds or KIND_TEXT)
    slot = length_m / max(n_defects, 1)
    defects = []
    for i in range(n_defects):
        along = float(rng.uniform(0.15, min(0.6, 0.45 * slot)))
        x0 = float(i * slot + rng.uniform(0.05 * slot, slot - along - 0.05 * slot))
        width = float(rng.uniform(0.25, 0.9))  # rad around the wall
        a0 = float(rng.uniform(0.0, TWO_PI))
        kind = kinds[i % len(kinds)]
        defects.append(
            {
                "id": f"D{i + 1:02d}",
                "kind": kind,
                "x_min_m": round(x0, 4),
                "x_max_m": round(x0 + along, 4),
                "angle_start_rad": a0,
                "angle_end_rad": a0 + width,
                "clock_start": _clock(a0),
                "clock_end": _clock(a0 + width),
                "severity": int(rng.integers(1, 4)),
            }
        )
    return {
        "scene": scene,
        "culvert": {
            "length_m": length_m,
            "radius_m": radius_m,
            "center_y_m": 0.0,
            "center_z_m": 0.1,
        },
        "defects": defects,
    }


def _clock(angle: float) -> float:
    h = (angle % TWO_PI) / TWO_PI * 12.0
    return 12.0 if h <= 1e-9 else h


def _free_patch(
    rng: np.random.Generator, truth: dict[str, Any], taken: list[tuple[float, float, float, float]]
) -> tuple[float, float, float, float]:
    """A wall patch (x0, x1, a0, a1) clear of every defect and earlier false alarm."""
    length = float(truth["culvert"]["length_m"])
    boxes = [
        (d["x_min_m"], d["x_max_m"], d["angle_start_rad"], d["angle_end_rad"])
        for d in truth["defects"]
    ] + taken
    for _ in range(2000):
        along = float(rng.uniform(0.1, 0.3))
        x0 = float(rng.uniform(0.0, length - along))
        width = float(rng.uniform(0.2, 0.5))
        a0 = float(rng.uniform(0.0, TWO_PI))
        cand = (x0, x0 + along, a0, a0 + width)
        if not any(_touch(cand, b, margin=0.1) for b in boxes):
            return cand
    raise ValueError("no free wall left for a false alarm: lower false_alarm_rate or lengthen")


def _touch(a: tuple[float, ...], b: tuple[float, ...], margin: float) -> bool:
    if a[1] + margin < b[0] or b[1] + margin < a[0]:
        return False
    for k in (-1, 0, 1):
        if min(a[3], b[3] + k * TWO_PI) + margin > max(a[2], b[2] + k * TWO_PI):
            return True
    return False


def simulate_findings(
    truth: dict[str, Any],
    errors: ErrorModel,
    rng: np.random.Generator,
    *,
    waypoint_spacing_m: float = 5.0,
) -> list[dict[str, Any]]:
    """Findings (dicts of the findings.json contract, without close-up paths) that a
    proposer-assessor pair with the given error model would produce on ``truth``.

    Each has a private ``_truth`` key: the defect id it came from, or None for a false alarm
    (removed before writing)."""
    R = float(truth["culvert"]["radius_m"])
    patches: list[tuple[tuple[float, float, float, float], str | None, str]] = []
    for d in truth["defects"]:
        if rng.random() < errors.miss_rate:
            continue
        x0, x1, a0, a1 = d["x_min_m"], d["x_max_m"], d["angle_start_rad"], d["angle_end_rad"]
        dx = rng.normal(0.0, errors.jitter_m) if errors.jitter_m else 0.0
        da = rng.normal(0.0, errors.jitter_m / R) if errors.jitter_m else 0.0
        # A proposal covers a part of the defect (VLM boxes are rarely exact): 70-100 %.
        shrink = float(rng.uniform(0.0, 0.15))
        ax, aa = (x1 - x0) * shrink, (a1 - a0) * shrink
        a_start = (a0 + aa + da) % TWO_PI
        patches.append(
            (
                (x0 + ax + dx, x1 - ax + dx, a_start, a_start + (a1 - a0) - 2 * aa),
                d["id"],
                d["kind"],
            )
        )
    taken: list[tuple[float, float, float, float]] = []
    n_fa = int(rng.binomial(len(truth["defects"]), min(errors.false_alarm_rate, 1.0)))
    for _ in range(n_fa):
        p = _free_patch(rng, truth, taken)
        taken.append(p)
        patches.append((p, None, "other"))
    patches.sort(key=lambda t: t[0][0])

    out: list[dict[str, Any]] = []
    per_wp: dict[int, int] = {}
    for (x0, x1, a0, a1), truth_id, kind in patches:
        xc, ac = 0.5 * (x0 + x1), 0.5 * (a0 + a1)
        wp = int(max(xc - 0.5, 0.0) // waypoint_spacing_m)
        per_wp[wp] = per_wp.get(wp, 0) + 1
        real = truth_id is not None
        rationale, description = KIND_TEXT[kind] if real else FALSE_ALARM_TEXT
        label = "Confirmed" if real else "Not Confirmed"
        if rng.random() < errors.assessment_error_rate:
            label = "Not Confirmed" if real else "Partially Confirmed"
        if label == "Not Confirmed":
            description = (
                "No defect visible in the close-ups; " + description[0].lower() + description[1:]
            )
        bx = float(rng.uniform(0.05, 0.7))
        by = float(rng.uniform(0.05, 0.7))
        bw, bh = float(rng.uniform(0.08, 0.25)), float(rng.uniform(0.08, 0.25))
        circle = CulvertCircle(R, truth["culvert"]["center_y_m"], truth["culvert"]["center_z_m"])
        c_S = wall_point(xc, ac, circle)
        clock = _clock(ac)
        out.append(
            {
                "id": f"W{wp:02d}-R{per_wp[wp]}",
                "x_m": round(xc, 4),
                "clock": round(clock, 4),
                "clock_label": format_clock(clock),
                "label": label,
                "description": description,
                "waypoint": wp,
                "frame": f"frames/W{wp:02d}.png",
                "box": [round(bx, 4), round(by, 4), round(bx + bw, 4), round(by + bh, 4)],
                "rationale": rationale,
                "confidence": round(float(rng.uniform(0.5, 0.95)), 3),
                "follow_up_probability": None,
                "center_S": [float(v) for v in c_S],
                "extent": {
                    "x_min_m": x0,
                    "x_max_m": x1,
                    "angle_start_rad": a0,
                    "angle_end_rad": a1,
                },
                "size_m": [round(x1 - x0, 4), round((a1 - a0) * R, 4)],
                "closeups": [],
                "viewpoint": None,
                "provenance": {
                    "proposal": {
                        "backend": "synthetic",
                        "model": "error-model",
                        "prompt": "propose-v1",
                    },
                    "assessment": {
                        "backend": "synthetic",
                        "model": "error-model",
                        "prompt": "assess-v1",
                    },
                },
                "merged_from": [],
                "warnings": [],
                "_truth": truth_id,
            }
        )
    # Follow-up probabilities sum to 1 over one frame (the proposer's contract).
    for wp in per_wp:
        group = [f for f in out if f["waypoint"] == wp]
        conf = np.array([f["confidence"] for f in group])
        for f, p in zip(group, conf / conf.sum(), strict=True):
            f["follow_up_probability"] = round(float(p), 4)
    return out


def aim_camera2(
    target_S: Sequence[float], x_m: float, t_G_C2: Sequence[float] = (0.06, 0.0, 0.0)
) -> tuple[float, float]:
    """(pan, tilt) in rad that point camera-2's optical axis from a gimbal at ``x_m`` at a
    CCF point (approximately: ignores the small lever arm of the camera on the head)."""
    d = np.asarray(target_S, dtype=np.float64) - np.array([x_m, 0.0, 0.0])
    pan = math.atan2(d[1], d[0])
    tilt = -math.atan2(d[2], math.hypot(d[0], d[1]))  # positive tilt looks down
    del t_G_C2
    return pan, tilt


# -- images --------------------------------------------------------------------------------
_KIND_RGB: dict[str | None, tuple[int, int, int]] = {
    "rust": (150, 70, 25),
    "corrosion": (110, 60, 40),
    "crack": (25, 25, 25),
    "spall": (95, 90, 85),
    "seepage": (30, 35, 40),
    "efflorescence": (215, 215, 205),
    "joint": (40, 40, 40),
    "debris": (70, 60, 45),
    "deformation": (80, 80, 90),
    None: (120, 120, 110),
}


def _wall_image(rng: np.random.Generator, w: int, h: int) -> Image.Image:
    """A dim culvert-like view: vignetted grey wall with corrugation bands and noise."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r = np.hypot((xx - w / 2) / (w / 2), (yy - h / 2) / (h / 2))
    base = 95.0 * np.clip(1.1 - 0.55 * r, 0.15, 1.0)
    bands = 10.0 * np.sin(xx / max(w, 1) * 40.0 + 3.0 * r)
    noise = rng.normal(0.0, 6.0, size=(h, w)).astype(np.float32)
    g = base + bands + noise
    rgb = np.stack([g * 0.95, g * 0.92, g * 0.85], -1)
    return Image.fromarray(np.clip(rgb, 0, 255).astype(np.uint8), "RGB")


def _blotch(
    img: Image.Image, box01: Sequence[float], kind: str | None, rng: np.random.Generator
) -> None:
    w, h = img.size
    x0, y0, x1, y1 = box01[0] * w, box01[1] * h, box01[2] * w, box01[3] * h
    d = ImageDraw.Draw(img)
    col = _KIND_RGB.get(kind, _KIND_RGB[None])
    for _ in range(12):
        cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
        rx, ry = rng.uniform(0.1, 0.35) * (x1 - x0), rng.uniform(0.1, 0.35) * (y1 - y0)
        d.ellipse([cx - rx, cy - ry, cx + rx, cy + ry], fill=col)


def _write_png(path: Path, img: Image.Image) -> str:
    return write_new(path, png_bytes(np.asarray(img.convert("RGB"))))


def write_synthetic_run(
    run_dir: str | Path,
    *,
    seed: int = 0,
    n_defects: int = 6,
    length_m: float = 30.0,
    errors: ErrorModel | None = None,
    rationale_override: dict[int, str] | None = None,
    frame_size: tuple[int, int] = (640, 360),
    closeup_size: tuple[int, int] = (612, 512),
    closeups_per_finding: int = 1,
    with_truth: bool = True,
    status: str = "completed",
) -> Path:
    """Write a synthetic run folder (see the module docstring) and return its path.

    ``rationale_override`` maps a finding's index (in x order) to a rationale text, e.g. a
    hostile one to test that the report escapes it. Images are small PNGs so tests stay fast.
    """
    errors = errors or ErrorModel()
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    truth = synthetic_truth(rng, n_defects=n_defects, length_m=length_m)
    findings = simulate_findings(truth, errors, rng)
    for i, text in (rationale_override or {}).items():
        findings[i]["rationale"] = text

    start = datetime(2026, 3, 14, 9, 30, tzinfo=UTC)
    events: list[dict[str, Any]] = []
    t_sim = 0.0

    def log(kind: str, **data: Any) -> None:
        events.append(
            {
                "seq": len(events),
                "type": kind,
                "t_sim_s": round(t_sim, 3),
                "t_wall": (start + timedelta(seconds=t_sim * 0.02)).isoformat(),
                **data,
            }
        )

    mission_id = f"synthetic-{seed:04d}"
    # Event layout as the mission's journal writes it (type, then the record under "event").
    log("mission_start", mission_id=mission_id, scene=truth["scene"] if with_truth else None)
    n_wp = math.ceil(length_m / 5.0)
    fw, fh = frame_size
    cw, ch = closeup_size
    for wp in range(n_wp):
        t_sim += 5.0 / 0.3
        mine = [f for f in findings if f["waypoint"] == wp]
        img = _wall_image(rng, fw, fh)
        for f in mine:
            kind = next((d["kind"] for d in truth["defects"] if d["id"] == f["_truth"]), None)
            _blotch(img, f["box"], kind, rng)
        rel = RunLayout.frame_rel(wp)
        sha = _write_png(run / rel, img)
        log(
            "observation",
            event={"frame": {"waypoint": wp, "x_m": wp * 5.0, "path": rel, "sha256": sha}},
        )
        log("vlm_request", key=f"propose:W{wp:02d}:primary", waypoint=wp, backend="synthetic")
        t_sim += 45.0
        rois = [{"box": f["box"], "rationale": f["rationale"]} for f in mine]
        log(
            "proposal",
            event={
                "proposal": {
                    "waypoint": wp,
                    "backend": "synthetic",
                    "rois": rois,
                    "latency_s": 45.0,
                }
            },
        )
        for f in mine:
            kind = next((d["kind"] for d in truth["defects"] if d["id"] == f["_truth"]), None)
            x_view = max(f["x_m"] - 0.8, 0.0)
            pan, tilt = aim_camera2(f["center_S"], x_view)
            pan = float(np.clip(pan, math.radians(-60), math.radians(60)))
            tilt = float(np.clip(tilt, math.radians(-22.5), math.radians(22.5)))
            f["viewpoint"] = {
                "feasible": True,
                "reason": None,
                "pan_deg": round(math.degrees(pan), 3),
                "tilt_deg": round(math.degrees(tilt), 3),
                "x_m": round(x_view, 4),
                "cost": round(float(rng.uniform(0.1, 1.0)), 4),
                "terms": {"coverage": round(float(rng.uniform(0, 0.2)), 4)},
            }
            for k in range(closeups_per_finding):
                t_sim += 15.0
                cimg = _wall_image(rng, cw, ch)
                _blotch(cimg, (0.25, 0.25, 0.75, 0.75), kind, rng)
                crel = f"closeups/{f['id']}-{k + 1}.png"
                csha = _write_png(run / crel, cimg)
                f["closeups"].append(
                    {
                        "path": crel,
                        "sha256": csha,
                        "pan_deg": f["viewpoint"]["pan_deg"],
                        "tilt_deg": f["viewpoint"]["tilt_deg"],
                        "x_m": f["viewpoint"]["x_m"],
                    }
                )
                # Close-up truth as the simulator leaves it: per-defect pixel counts.
                counts = {f["_truth"]: int(0.18 * cw * ch)} if f["_truth"] else {}
                meta = {"defect_ids": [d["id"] for d in truth["defects"]], "pixel_counts": counts}
                write_new(run / RunLayout.truth_rel(crel), truth_bytes(meta))
                log(
                    "capture",
                    event={"capture": {"roi_ids": [f["id"]], "path": crel, "sha256": csha}},
                )
            log("vlm_request", key=f"assess:{f['id']}:primary", roi_id=f["id"], backend="synthetic")
            t_sim += 30.0
            log(
                "assessment",
                event={"assessment": {"roi_id": f["id"], "label": f["label"], "latency_s": 30.0}},
            )
    log("mission_end", status=status)

    for f in findings:
        f.pop("_truth")
    doc = {
        "schema": FINDINGS_SCHEMA,
        "mission_id": mission_id,
        "scene": truth["scene"] if with_truth else None,
        "findings": findings,
        "summary": {
            "status": status,
            "waypoints": n_wp,
            "length_covered_m": float(length_m),
            "sim_time_s": round(t_sim, 3),
            "wall_time_s": round(t_sim * 0.02, 3),
        },
    }
    mission = {
        "mission_id": mission_id,
        "scene": truth["scene"] if with_truth else None,
        "seed": seed,
        "started": start.isoformat(),
        "config": {"waypoint_spacing_m": 5.0, "proposer": "synthetic", "assessor": "synthetic"},
        "rig": rig_to_json(load_rig()),  # the camera-2 aim above uses the default rig's limits
        "versions": {"culvert_vision": "synthetic"},
    }
    layout = RunLayout(run)
    write_mission(run, mission)
    write_findings(run, doc)
    if with_truth:
        atomic_write_json(layout.truth_json, truth)
    atomic_write_text(layout.journal, "".join(json.dumps(e) + "\n" for e in events))
    return run


def shift_finding(f: dict[str, Any], dx: float) -> None:
    """Move a findings.json finding ``dx`` metres along the barrel (an odometry offset)."""
    f["x_m"] += dx
    f["center_S"][0] += dx
    f["extent"]["x_min_m"] += dx
    f["extent"]["x_max_m"] += dx
    f["viewpoint"]["x_m"] += dx
    for c in f["closeups"]:
        c["x_m"] += dx


def grow(f: dict[str, Any], k_along: float, k_around: float) -> None:
    """Scale a finding's extent about its centre (a defect that grew between inspections)."""
    e = f["extent"]
    xc, h = 0.5 * (e["x_min_m"] + e["x_max_m"]), 0.5 * (e["x_max_m"] - e["x_min_m"]) * k_along
    ac = 0.5 * (e["angle_start_rad"] + e["angle_end_rad"])
    ha = 0.5 * (e["angle_end_rad"] - e["angle_start_rad"]) * k_around
    e.update(x_min_m=xc - h, x_max_m=xc + h, angle_start_rad=ac - ha, angle_end_rad=ac + ha)
    f["size_m"] = [f["size_m"][0] * k_along, f["size_m"][1] * k_around]
