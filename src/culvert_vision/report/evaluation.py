"""Evaluation of a run against ground truth (simulator runs: ``truth.json`` in the run folder).

Pure metric functions on wall patches, labels and poses come first; :func:`evaluate_run` is the
thin rim that reads the run folder.

Matching rule (issue 7): a proposal matches a defect when their wall patches overlap by
IoU >= 0.1 in unrolled (x, wall angle) coordinates, or the proposal's centre lies inside the
defect. Patches and their overlap are :mod:`culvert_vision.geometry.wallpatch` (wrap-aware at
the crown; the same maths as the mission's ROI merging). IoU is invariant to scaling an axis,
so (x, angle) and (x, arc length) give the same value.

- recall: fraction of real defects matched by at least one proposal;
- precision: fraction of proposals that match at least one real defect;
- per kind: recall over the defects of a (truth) kind, precision over the proposals of a
  (derived, see kinds.py) kind;
- localisation error: distance on the unrolled wall (m) from a matched proposal's centre to its
  defect's centre, arc length at the culvert radius across;
- assessment accuracy: Confirmed / Partially Confirmed on proposals that match a defect,
  Not Confirmed on false alarms; unassessed proposals are counted, not scored;
- close-up quality: for each close-up pose, the fraction of the ROI's wall patch (and of the
  matched true defect) inside camera-2's frame, the range to the patch centre, the obliquity
  (angle between the viewing ray and the wall normal) and the ground sampling distance; where
  the simulator left close-up truth (``closeups/*.truth.npz``), whether the close-ups of a
  matched finding show its defect and how much of the image it fills.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.core.kinds import kind_of_text
from culvert_vision.errors import UserError
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import (
    CulvertCircle,
    clock_to_angle,
    inward_normal,
    wall_point,
)
from culvert_vision.geometry.rig import Rig
from culvert_vision.geometry.transforms import apply_transform, invert_transform
from culvert_vision.geometry.wallpatch import TWO_PI, WallPatch, patch_iou
from culvert_vision.report.findings import Finding, FindingsFile, load_findings
from culvert_vision.runfolder import RunLayout, read_truth
from culvert_vision.runfolder.findings import POSITIVE_LABELS

IOU_MIN = 0.1


def match_matrix(
    proposals: Sequence[WallPatch],
    centres: Sequence[tuple[float, float]],
    defects: Sequence[WallPatch],
    iou_min: float = IOU_MIN,
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """(P, D) match flags and IoUs: IoU >= ``iou_min`` or proposal centre (x, angle) inside."""
    P, D = len(proposals), len(defects)
    iou = np.zeros((P, D))
    match = np.zeros((P, D), dtype=bool)
    for i, (p, (cx, ca)) in enumerate(zip(proposals, centres, strict=True)):
        for j, d in enumerate(defects):
            iou[i, j] = patch_iou(p, d)
            match[i, j] = iou[i, j] >= iou_min or d.contains(cx, ca)
    return match, iou


def wall_distance_m(
    x0: float, a0: float, x1: float, a1: float, radius_m: float
) -> tuple[float, float, float]:
    """(distance, |dx|, arc) between two wall points, arc = radius * wrapped angle difference."""
    da = abs((a1 - a0 + math.pi) % TWO_PI - math.pi)
    dx = abs(x1 - x0)
    arc = radius_m * da
    return math.hypot(dx, arc), dx, arc


def _rate(num: int, den: int) -> float | None:
    return num / den if den else None


def detection_metrics(
    match: NDArray[np.bool_], proposal_kinds: Sequence[str], defect_kinds: Sequence[str]
) -> dict[str, Any]:
    """Recall, precision and their per-kind breakdown from a (P, D) match matrix."""
    P, D = match.shape
    detected: NDArray[np.bool_] = np.asarray(match.any(axis=0)) if P else np.zeros(D, dtype=bool)
    true_pos: NDArray[np.bool_] = np.asarray(match.any(axis=1)) if D else np.zeros(P, dtype=bool)
    per_kind: dict[str, dict[str, Any]] = {}
    for k in sorted(set(proposal_kinds) | set(defect_kinds)):
        dsel = np.array([dk == k for dk in defect_kinds], dtype=bool)
        psel = np.array([pk == k for pk in proposal_kinds], dtype=bool)
        nd, np_ = int(dsel.sum()), int(psel.sum())
        nde = int(detected[dsel].sum()) if nd else 0
        ntp = int(true_pos[psel].sum()) if np_ else 0
        per_kind[k] = {
            "defects": nd,
            "detected": nde,
            "recall": _rate(nde, nd),
            "proposals": np_,
            "true_positives": ntp,
            "precision": _rate(ntp, np_),
        }
    # Kind agreement on matched pairs: does the text name the kind of the defect it found?
    pairs = [(i, j) for i in range(P) for j in range(D) if match[i, j]]
    agree = sum(proposal_kinds[i] == defect_kinds[j] for i, j in pairs)
    return {
        "defects": D,
        "proposals": P,
        "detected": int(detected.sum()),
        "true_positives": int(true_pos.sum()),
        "false_alarms": int(P - true_pos.sum()),
        "missed": int(D - detected.sum()),
        "duplicates": int(max(0, int(true_pos.sum()) - int(detected.sum()))),
        "recall": _rate(int(detected.sum()), D),
        "precision": _rate(int(true_pos.sum()), P),
        "kind_agreement": _rate(agree, len(pairs)),
        "per_kind": per_kind,
    }


def assessment_accuracy(labels: Sequence[str | None], is_real: Sequence[bool]) -> dict[str, Any]:
    """Accuracy of assessment labels: positive (Confirmed/Partially) on real defects,
    Not Confirmed on false alarms. ``None`` labels (not assessed) are counted apart."""
    ok_real = n_real = ok_fa = n_fa = unassessed = confirmed = confirmed_real = 0
    for lab, real in zip(labels, is_real, strict=True):
        if lab is None:
            unassessed += 1
            continue
        if lab == "Confirmed":
            confirmed += 1
            confirmed_real += bool(real)
        if real:
            n_real += 1
            ok_real += lab in POSITIVE_LABELS
        else:
            n_fa += 1
            ok_fa += lab == "Not Confirmed"
    return {
        "accuracy": _rate(ok_real + ok_fa, n_real + n_fa),
        "on_defects": _rate(ok_real, n_real),
        "on_false_alarms": _rate(ok_fa, n_fa),
        # What a reader of the report needs most: how many of the Confirmed are real.
        "confirmed": confirmed,
        "confirmed_real": confirmed_real,
        "confirmed_precision": _rate(confirmed_real, confirmed),
        "assessed": n_real + n_fa,
        "unassessed": unassessed,
    }


def patch_samples(patch: WallPatch, n: int = 9) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Grid samples (n*n,) of x and angle over a patch."""
    xs = np.linspace(patch.x_min, patch.x_max, n)
    a_s = np.linspace(patch.a_start, patch.a_end, n)
    X, A = np.meshgrid(xs, a_s, indexing="ij")
    return X.ravel(), np.mod(A.ravel(), TWO_PI)


def patch_in_view(
    patch: WallPatch,
    circle: CulvertCircle,
    camera: PinholeCamera,
    T_S_C: NDArray[np.float64],
    max_range_m: float = math.inf,
    n: int = 9,
) -> float:
    """Fraction of a wall patch's sample points (n*n grid) in front of a camera at ``T_S_C``
    (4,4), inside its image and within ``max_range_m``."""
    xs, a_s = patch_samples(patch, n)
    p_S = wall_point(xs, a_s, circle)
    p_C = apply_transform(invert_transform(T_S_C), p_S)
    uv, z = camera.project(p_C)
    rng = np.linalg.norm(p_C, axis=-1)
    ok = (z > 0) & camera.in_image(np.nan_to_num(uv, nan=-1e9)) & (rng <= max_range_m)
    return float(np.mean(ok))


def patch_in_views(
    patch: WallPatch,
    circle: CulvertCircle,
    camera: PinholeCamera,
    T_S_Cs: NDArray[np.float64],
    max_range_m: float = math.inf,
    n: int = 9,
) -> NDArray[np.float64]:
    """:func:`patch_in_view` for K poses of one camera at once: ``T_S_Cs`` (K, 4, 4) -> (K,)
    fractions, each the one :func:`patch_in_view` gives (the same arithmetic per pose: the
    wall samples are computed once, the K inverses and projections in one array)."""
    T = np.asarray(T_S_Cs, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"T_S_Cs must have shape (K, 4, 4), got {T.shape}")
    xs, a_s = patch_samples(patch, n)
    p_S = wall_point(xs, a_s, circle)
    T_C_S = invert_transform(T)
    # p @ R.T + t per pose, as apply_transform does for one pose.
    p_C = np.matmul(p_S[None], np.swapaxes(T_C_S[:, :3, :3], -1, -2)) + T_C_S[:, None, :3, 3]
    uv, z = camera.project(p_C)
    rng = np.linalg.norm(p_C, axis=-1)
    ok = (z > 0) & camera.in_image(np.nan_to_num(uv, nan=-1e9)) & (rng <= max_range_m)
    return np.mean(ok, axis=-1)


def view_quality(
    patch: WallPatch, circle: CulvertCircle, rig: Rig, pan_rad: float, tilt_rad: float, x_m: float
) -> dict[str, float]:
    """How camera-2 at (pan, tilt, x) sees a wall patch: fraction of the patch in frame (in
    front of the camera and inside the image), range (m) and obliquity (deg) at the patch
    centre, ground sampling distance (mm per pixel) at the centre."""
    in_frame = patch_in_view(patch, circle, rig.camera2, rig.T_S_C2(pan_rad, tilt_rad, x_m))
    xc, ac = patch.centre
    c_S = wall_point(xc, ac, circle)
    eye_S = rig.camera2_centre_S(pan_rad, tilt_rad, x_m)
    ray = c_S - eye_S
    rng_m = float(np.linalg.norm(ray))
    n_S = inward_normal(c_S[None, :], circle)[0]
    cos_ob = float(np.clip(-ray @ n_S / max(rng_m, 1e-12), -1.0, 1.0))
    return {
        "in_frame": in_frame,
        "range_m": rng_m,
        "obliquity_deg": math.degrees(math.acos(cos_ob)),
        "gsd_mm_px": 1000.0 * rng_m / rig.camera2.fx,
    }


def _stats(values: Sequence[float]) -> dict[str, float | int | None]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"n": 0, "mean": None, "median": None, "max": None}
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "max": float(v.max()),
    }


def finding_patch(f: Finding, radius_m: float) -> WallPatch | None:
    """The finding's wall patch: its extent, else its size around its centre, else a point;
    None when it was not placed on the wall."""
    if f.extent is not None:
        return WallPatch.of_extent(f.extent)
    if f.x_m is None or f.clock is None:
        return None
    a = float(clock_to_angle(f.clock))
    along, around = f.size_m if f.size_m else (0.0, 0.0)
    half_a = 0.5 * around / radius_m
    return WallPatch.normalised(f.x_m - along / 2, f.x_m + along / 2, a - half_a, a + half_a)


def truth_patches(truth: dict[str, Any]) -> tuple[list[WallPatch], list[str], list[str]]:
    """Defect patches, normalised kinds and ids of a ``truth.json`` document."""
    patches: list[WallPatch] = []
    kinds: list[str] = []
    ids: list[str] = []
    for d in truth.get("defects", []):
        patches.append(
            WallPatch.normalised(
                d["x_min_m"], d["x_max_m"], d["angle_start_rad"], d["angle_end_rad"]
            )
        )
        raw = str(d.get("kind", ""))
        k = kind_of_text(raw)
        kinds.append(k if k != "other" else (raw or "other"))
        ids.append(str(d.get("id", len(ids))))
    return patches, kinds, ids


def truth_circle(truth: dict[str, Any]) -> CulvertCircle:
    c = truth["culvert"]
    return CulvertCircle(
        float(c["radius_m"]), float(c.get("center_y_m", 0.0)), float(c.get("center_z_m", 0.0))
    )


def _best_match(match: NDArray[np.bool_], iou: NDArray[np.float64], i: int) -> int | None:
    """The defect proposal i matches best (highest IoU among its matches), or None."""
    js = np.flatnonzero(match[i])
    return None if js.size == 0 else int(js[np.argmax(iou[i, js])])


def _localisation(
    fl: Sequence[Finding],
    centres: Sequence[tuple[float, float]],
    match: NDArray[np.bool_],
    iou: NDArray[np.float64],
    dpatches: Sequence[WallPatch],
    dids: Sequence[str],
    radius_m: float,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Distance on the wall from each matched proposal's centre to its best defect's centre
    (stats, along x and around), and the matched pairs."""
    loc, loc_x, loc_arc, pairs = [], [], [], []
    for i, f in enumerate(fl):
        j = _best_match(match, iou, i)
        if j is None:
            continue
        dx, da = dpatches[j].centre
        dist, ex, earc = wall_distance_m(centres[i][0], centres[i][1], dx, da, radius_m)
        loc.append(dist)
        loc_x.append(ex)
        loc_arc.append(earc)
        pairs.append({"finding": f.id, "defect": dids[j], "iou": float(iou[i, j]), "error_m": dist})
    return {**_stats(loc), "x": _stats(loc_x), "arc": _stats(loc_arc)}, pairs


def _closeup_quality(
    fl: Sequence[Finding],
    patches: Sequence[WallPatch | None],
    match: NDArray[np.bool_],
    iou: NDArray[np.float64],
    dpatches: Sequence[WallPatch],
    circle: CulvertCircle,
    rig: Rig,
) -> dict[str, Any]:
    """For each placed proposal with close-up poses: its best view's quality, and how much of
    its best matching defect the best pose frames."""
    roi_q: list[dict[str, float]] = []
    defect_frac: list[float] = []
    for i, f in enumerate(fl):
        patch = patches[i]
        if patch is None:
            continue
        poses = [
            (math.radians(c.pan_deg), math.radians(c.tilt_deg), c.x_m)
            for c in f.closeups
            if c.pan_deg is not None and c.tilt_deg is not None and c.x_m is not None
        ]
        if not poses:
            continue
        qs = [view_quality(patch, circle, rig, p, t, x) for p, t, x in poses]
        roi_q.append(max(qs, key=lambda q: q["in_frame"]))
        j = _best_match(match, iou, i)
        if j is not None:
            defect_frac.append(
                max(
                    view_quality(dpatches[j], circle, rig, p, t, x)["in_frame"] for p, t, x in poses
                )
            )
    return {
        "closeups": sum(len(f.closeups) for f in fl),
        "rois_with_pose": len(roi_q),
        "roi_in_frame": _stats([q["in_frame"] for q in roi_q]),
        "defect_in_frame": _stats(defect_frac),
        "range_m": _stats([q["range_m"] for q in roi_q]),
        "obliquity_deg": _stats([q["obliquity_deg"] for q in roi_q]),
        "gsd_mm_px": _stats([q["gsd_mm_px"] for q in roi_q]),
        "planner_terms": _planner_terms(fl),
    }


def evaluate(
    findings: FindingsFile, truth: dict[str, Any], rig: Rig | None = None
) -> dict[str, Any]:
    """All ground-truth metrics of a run (see the module docstring). ``rig`` enables the
    close-up quality block (camera-2 model and mounting). Stages: match proposals to defects,
    detection metrics, localisation, assessment accuracy, close-up quality."""
    circle = truth_circle(truth)
    R = circle.radius_m
    fl = findings.findings
    maybe = [finding_patch(f, R) for f in fl]
    placed = [i for i, p in enumerate(maybe) if p is not None]
    props = [p if p is not None else WallPatch(0.0, 0.0, 0.0, 0.0) for p in maybe]
    centres = [_centre(f, p) for f, p in zip(fl, props, strict=True)]
    dpatches, dkinds, dids = truth_patches(truth)
    # Unplaced proposals match nothing: a defect the pipeline could not locate is not found.
    match = np.zeros((len(fl), len(dpatches)), dtype=bool)
    iou = np.zeros((len(fl), len(dpatches)))
    if placed:
        m, u = match_matrix([props[i] for i in placed], [centres[i] for i in placed], dpatches)
        match[placed], iou[placed] = m, u
    out = detection_metrics(match, [f.kind for f in fl], dkinds)
    out["unplaced"] = len(fl) - len(placed)
    out["localisation_error_m"], out["matches"] = _localisation(
        fl, centres, match, iou, dpatches, dids, R
    )
    out["missed_defects"] = [dids[j] for j in range(len(dids)) if not match[:, j].any()]
    out["false_alarm_ids"] = [fl[i].id for i in range(len(fl)) if not match[i].any()]
    is_real = [bool(match[i].any()) for i in range(len(fl))]
    out["assessment"] = assessment_accuracy([f.label for f in fl], is_real)
    if rig is not None:
        out["closeup_quality"] = _closeup_quality(fl, maybe, match, iou, dpatches, circle, rig)
    return out


def _centre(f: Finding, p: WallPatch) -> tuple[float, float]:
    if f.x_m is not None and f.clock is not None:
        return f.x_m, float(clock_to_angle(f.clock))
    return p.centre


def _planner_terms(fl: Sequence[Finding]) -> dict[str, dict[str, float | int | None]]:
    """Mean of each viewpoint cost term the planner reported (names are the planner's)."""
    acc: dict[str, list[float]] = {}
    for f in fl:
        if f.viewpoint is None:
            continue
        for k, v in f.viewpoint.terms.items():
            if v is not None:
                acc.setdefault(k, []).append(float(v))
    return {k: _stats(v) for k, v in sorted(acc.items())}


class EvaluationError(UserError, ValueError):
    """The run cannot be evaluated (no ground truth, unreadable files); says what is missing."""


def load_truth(run_dir: str | Path) -> dict[str, Any]:
    p = RunLayout(Path(run_dir)).truth_json
    if not p.is_file():
        raise EvaluationError(
            f"{p} not found: evaluation against ground truth needs a simulator run "
            "(`culvert-vision inspect --sim SCENE`); for a real culvert use review sheets "
            "(`culvert-vision review-sheet`)"
        )
    try:
        truth = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise EvaluationError(f"{p}: not readable as JSON ({exc})") from None
    if not isinstance(truth, dict) or "culvert" not in truth or "defects" not in truth:
        raise EvaluationError(f"{p}: expected an object with 'culvert' and 'defects' keys")
    return truth


def closeup_truth_quality(
    matches: Sequence[dict[str, Any]], seen: dict[str, list[tuple[dict[str, int], int]]]
) -> dict[str, Any]:
    """Close-up quality from the simulator's close-up truth: for each matched finding, whether
    its close-ups show its defect at all and what fraction of the image the defect fills.

    ``seen`` maps a finding id to (pixel counts by defect id, image pixels) per close-up."""
    shown: list[float] = []
    fill: list[float] = []
    for m in matches:
        views = seen.get(m["finding"])
        if not views:
            continue
        fracs = [counts.get(m["defect"], 0) / max(n_px, 1) for counts, n_px in views]
        shown.append(float(max(fracs) > 0))
        fill.append(max(fracs))
    return {
        "findings_with_truth": len(shown),
        "defect_shown": _stats(shown)["mean"],
        "defect_image_fraction": _stats(fill),
    }


def _read_closeup_truth(
    run: Path, findings: FindingsFile
) -> dict[str, list[tuple[dict[str, int], int]]]:
    """Per finding: the simulator's per-defect pixel counts of each close-up (sim runs write
    ``closeups/<stop>.truth.npz`` beside the image), and the image's pixel count."""
    from PIL import Image

    out: dict[str, list[tuple[dict[str, int], int]]] = {}
    layout = RunLayout(run)
    for f in findings.findings:
        for c in f.closeups:
            tp, img = layout.resolve(RunLayout.truth_rel(c.path)), layout.resolve(c.path)
            if tp is None or img is None or not (tp.is_file() and img.is_file()):
                continue
            try:
                meta = read_truth(tp)
                with Image.open(img) as im:
                    n_px = im.size[0] * im.size[1]
            except (OSError, ValueError, KeyError):
                continue
            counts = {str(k): int(v) for k, v in (meta.get("pixel_counts") or {}).items()}
            out.setdefault(f.id, []).append((counts, n_px))
    return out


def evaluate_run(run_dir: str | Path, condition: Any = None) -> dict[str, Any]:
    """Evaluate a run folder against its ``truth.json``: recall, precision, per_kind,
    localisation error, assessment accuracy, close-up quality, and the condition coding
    (``condition``: a ``ConditionReport`` already computed, else computed here)."""
    from culvert_vision.runfolder import rig_of_run

    run = Path(run_dir)
    findings = load_findings(run)
    truth = load_truth(run)
    rig, rig_note = rig_of_run(run)
    out = evaluate(findings, truth, rig)
    seen = _read_closeup_truth(run, findings)
    if seen and "closeup_quality" in out:
        out["closeup_quality"]["truth"] = closeup_truth_quality(out["matches"], seen)
    out["run"] = str(run)
    out["scene"] = truth.get("scene")
    out["mission_id"] = findings.mission_id
    if rig_note:
        out.setdefault("notes", []).append(rig_note)
    from culvert_vision.condition.evaluate import evaluate_condition_run

    out["condition"] = evaluate_condition_run(run, out["matches"], truth, condition)
    return out
