"""Fit the learned stages of the offline proposer and assessor on generated scenes.

Training data come only from generated scenes of the training seeds (``offline_common.
TRAIN_SEEDS``; never ``culvert-110`` nor the benchmark's held-out seeds):

- proposer: every candidate region of camera-1 frames every 2.5 m (the offline mission's
  spacing, offset per seed), with its measurements (``offline.region_features``, the previous
  frame's candidates on the same wall included, as the mission's proposer sees them; every
  fourth frame without, as at the first waypoint or after a 5 m step) and whether its wall
  patch, placed as the mission places it, matches a true defect (the evaluation's rule);
- assessor: camera-2 close-ups (a quarter of full resolution) aimed at the proposer's top
  candidates, with the close-up's measurements (``offline.closeup_features``) and the same
  label.

Stages: ``collect`` (renders; about 40 s a seed on one core, so chunks of seeds may run in
parallel into several files), ``fit`` (a minute; reads every ``--data`` file),
``operating-point`` (the proposer's ``min_probability``, chosen on the tuning seeds
``offline_common.TUNING_SEEDS``, neither trained on nor held out: see
:func:`operating_point`). ``fit`` writes the model files into the package
(``src/culvert_vision/perception/offline/*_model.onnx``): the only thing this script
writes into the repository. ``fit`` needs the ``[train]`` extra (scikit-learn's
``HistGradientBoostingClassifier``, converted to ONNX by skl2onnx); the
package runs the files with onnxruntime alone.

Run: .venv/bin/python tools/offline_training.py collect --data /tmp/a.npz --seeds 1001 1050
     .venv/bin/python tools/offline_training.py collect --data /tmp/b.npz --seeds 1051 1100
     .venv/bin/python tools/offline_training.py fit --data /tmp/a.npz /tmp/b.npz
     .venv/bin/python tools/offline_training.py operating-point
(here, not in benchmarks/: ``make bench`` runs every script there)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import offline_common as oc

CLOSEUPS_PER_FRAME = 3
SPACING_M = 2.5
#: The numbers of the numpy trees this replaced (80 depth-3 trees at rate 0.1, at least 10 rows
#: a leaf, L2 1). On the validation seeds of the shipped models' data (fit's split), log loss
#: 0.102 against 0.109 for the numpy trees (proposer) and 0.217 against 0.219 (assessor);
#: 150 trees at 0.05 gave 0.106 and 0.225.
HYPER: dict[str, Any] = {
    "max_iter": 80,
    "max_depth": 3,
    "max_leaf_nodes": None,
    "learning_rate": 0.1,
    "min_samples_leaf": 10,
    "l2_regularization": 1.0,
}


def collect(data: Path, seeds: list[int]) -> None:
    from culvert_vision.config.rig import load_rig
    from culvert_vision.perception.offline import (
        OfflineAssessor,
        OfflineProposer,
        region_features,
        select,
    )

    # Every candidate, as the learned stage sees them (with the previous view's evidence).
    proposer = OfflineProposer(select=False)
    assessor = OfflineAssessor(learned=False)
    rig0 = load_rig()
    Xp, yp, gp, Xa, ya, ga = [], [], [], [], [], []
    t0 = time.perf_counter()
    for seed in seeds:
        scene = oc.scene_for(f"generated:{seed}")
        defects, ids = oc.truth_patches(scene)
        robot, rig = oc.make_robot(scene, rig0, seed)
        xs = np.arange((seed % 2) * 1.25, scene.length_m - 1.0, SPACING_M)
        prev = None
        for k, f in enumerate(list(oc.frames(robot, xs))):
            found, meta = proposer.candidates(f)
            previous = proposer.previous_view(f, prev) if k % 4 != 3 else None
            anomalies = select(found, meta, proposer.config, previous)
            prev = f
            if not anomalies:
                continue
            X = region_features(anomalies)
            pats = [oc.place(a.box, f, scene) for a in anomalies]
            y = [bool(oc.match(p, defects, ids)) for p in pats]
            Xp.append(X)
            yp += y
            gp += [seed] * len(y)
            for _a, p, lab in list(zip(anomalies, pats, y, strict=True))[:CLOSEUPS_PER_FRAME]:
                if p is None:
                    continue
                c = oc.closeup(robot, rig, p, scene)
                if c is None:
                    continue
                Xa.append(assessor.features(c, f))
                ya.append(lab)
                ga.append(seed)
        print(
            f"seed {seed}: {len(yp)} regions ({sum(yp)} defects), {len(ya)} close-ups "
            f"({sum(ya)} defects), {time.perf_counter() - t0:.0f} s",
            flush=True,
        )
        np.savez(
            data,
            Xp=np.concatenate(Xp),
            yp=np.asarray(yp),
            gp=np.asarray(gp),
            Xa=np.asarray(Xa),
            ya=np.asarray(ya),
            ga=np.asarray(ga),
        )


#: Thresholds ``operating-point`` tries, and the rule it chooses by: the lowest threshold (the
#: most recall) at which the tuning scenes' proposals reach ``TARGET_PRECISION``, the held-out
#: precision of the numpy trees the ONNX models replaced (issue 20: the figures must stay).
#: The largest F1, tried first, kept raising the threshold to the end of the grid (0.40,
#: recall 0.75 on the tuning scenes where 0.10-0.22 keep 0.78): it trades the recall the
#: issue says must stay.
TARGET_PRECISION = 0.73
THRESHOLDS = tuple(round(t, 2) for t in np.arange(0.05, 0.401, 0.01))


def frame_scores(seeds: list[int], spacing_m: float = SPACING_M) -> list[dict[str, Any]]:
    """Every camera-1 frame of the generated scenes of ``seeds``, as the offline mission sees
    them (every ``spacing_m`` from the portal, the previous waypoint's frame as second view):
    :func:`score_frame`'s row of each. What :func:`operating_curve` chooses among."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.perception.offline import OfflineProposer

    proposer = OfflineProposer(select=False)
    rig0 = load_rig()
    out: list[dict[str, Any]] = []
    for seed in seeds:
        t0 = time.perf_counter()
        name = f"generated:{seed}"
        scene = oc.scene_for(name)
        robot, _ = oc.make_robot(scene, rig0, 0)
        prev = None
        for f in list(oc.frames(robot, np.arange(0.0, scene.length_m - 1.0 + 1e-9, spacing_m))):
            out.append(score_frame(proposer, f, prev, scene, name))
            prev = f
        print(f"{name}: {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def score_frame(proposer: Any, frame: Any, previous: Any, scene: Any, name: str) -> dict[str, Any]:
    """One frame as the learned stage sees it before its choice: the shipped model's
    P(defect) of every candidate (``p``, in the candidates' order, with the previous frame's
    evidence as the mission gives it) and the ids of the true defects each candidate's wall
    patch matches (``hits``, the evaluation's rule). ``proposer``: an ``OfflineProposer``
    with ``select=False``."""
    from culvert_vision.perception.offline import region_features, select
    from culvert_vision.perception.offline.features import _proposer_model

    defects, ids = oc.truth_patches(scene)
    found, meta = proposer.candidates(frame)
    an = select(found, meta, proposer.config, proposer.previous_view(frame, previous))
    p = _proposer_model(proposer.config).predict_proba(
        region_features(an, int(meta.get("work_px", 1)))
    )
    hits = [oc.match(oc.place(a.box, frame, scene), defects, ids) for a in an]
    return {"scene": name, "defects": ids, "p": p.tolist(), "hits": hits}


def operating_curve(
    frames: list[dict[str, Any]], thresholds: tuple[float, ...], max_rois: int = 3
) -> list[dict[str, Any]]:
    """Recall and precision of the proposals at each threshold, chosen per frame as the
    proposer chooses (``features._select``: the candidates at the threshold or above, most
    probable first, ``max_rois`` at most). ``frames``: :func:`frame_scores`' rows. Recall is
    over every scene's defects (those matched by at least one proposal), precision over the
    proposals (those matching a defect)."""
    defects = {(f["scene"], d) for f in frames for d in f["defects"]}
    rows = []
    for t in thresholds:
        found: set[tuple[str, str]] = set()
        n, tp = 0, 0
        for f in frames:
            p = np.asarray(f["p"], dtype=np.float64)
            for i in np.argsort(-p, kind="stable")[:max_rois]:
                if p[i] < t:
                    break
                n += 1
                tp += bool(f["hits"][i])
                found |= {(f["scene"], d) for d in f["hits"][i]}
        recall = len(found) / len(defects) if defects else 0.0
        precision = tp / n if n else 0.0
        f1 = 2 * recall * precision / (recall + precision) if recall + precision else 0.0
        rows.append(
            {
                "min_probability": float(t),
                "recall": recall,
                "found": len(found),
                "defects": len(defects),
                "rois": n,
                "precision": precision,
                "f1": f1,
            }
        )
    return rows


def choose_operating_point(
    curve: list[dict[str, Any]], target_precision: float = TARGET_PRECISION
) -> dict[str, Any]:
    """The row of :func:`operating_curve` with the lowest threshold whose precision reaches
    ``target_precision``; where none does, the most precise (the lower threshold of equals)."""
    ok = [r for r in curve if r["precision"] >= target_precision]
    if ok:
        return min(ok, key=lambda r: r["min_probability"])
    best = max(r["precision"] for r in curve)
    return min(
        (r for r in curve if r["precision"] >= best - 1e-9), key=lambda r: r["min_probability"]
    )


def operating_point(seeds: list[int], dump: Path | None, load: Path | None) -> dict[str, Any]:
    """Print the operating curve of the tuning scenes and the chosen threshold (JSON last).
    ``load``: frames written by an earlier run's ``dump`` (no rendering)."""
    frames = json.loads(load.read_text()) if load is not None else frame_scores(seeds)
    if dump is not None:
        dump.write_text(json.dumps(frames))
    curve = operating_curve(frames, THRESHOLDS)
    for r in curve:
        print(
            f"  P >= {r['min_probability']:.2f}: recall {r['recall']:.3f} "
            f"({r['found']}/{r['defects']}), {r['rois']} ROIs, precision {r['precision']:.3f}, "
            f"F1 {r['f1']:.3f}"
        )
    chosen = choose_operating_point(curve)
    scenes = sorted({f["scene"] for f in frames})
    print(
        f"chosen min_probability {chosen['min_probability']:.2f} (the lowest reaching precision "
        f"{TARGET_PRECISION} on {len(scenes)} scenes, {scenes[0]} ... {scenes[-1]}): recall "
        f"{chosen['recall']:.3f}, precision {chosen['precision']:.3f}"
    )
    res = {"scenes": scenes, "target_precision": TARGET_PRECISION, "chosen": chosen, "curve": curve}
    print(json.dumps(res))
    return res


def make_classifier(**hyper: Any) -> Any:
    """scikit-learn's histogram gradient boosting on the log loss, as the stages are fitted
    (``HYPER`` unless overridden). Deterministic: no early stopping, no subsampling."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    return HistGradientBoostingClassifier(
        **{**HYPER, **hyper}, early_stopping=False, random_state=0
    )


def fit_classifier(X: np.ndarray, y: np.ndarray, **hyper: Any) -> Any:
    """The classifier fitted on X (N, F) and y (N,) in {0, 1}, features prepared as the
    runtime prepares them (``learned.prepare``)."""
    from threadpoolctl import threadpool_limits

    from culvert_vision.perception.offline.learned import prepare

    # One thread: a few thousand rows gain nothing from OpenMP, and on a loaded machine its
    # spinning threads make the fit a hundred times slower.
    with threadpool_limits(1):
        return make_classifier(**hyper).fit(prepare(X), np.asarray(y, dtype=np.int64))


def to_onnx_file(
    clf: Any, features: tuple[str, ...], info: dict[str, Any], X_check: np.ndarray, path: Path
) -> None:
    """Convert a fitted classifier with skl2onnx and write it to ``path``, with the metadata
    ``learned.load_classifier`` reads: the feature names, ``info`` (where it was trained) and
    scikit-learn's probabilities on the rows ``X_check`` (so the shipped file can be checked
    against the model it came from without scikit-learn)."""
    import onnx
    import sklearn
    from skl2onnx import to_onnx

    from culvert_vision.perception.offline import learned

    Xc = learned.prepare(X_check)
    onx = to_onnx(
        clf,
        Xc[:1],
        options={"zipmap": False},
        target_opset={"": 17, "ai.onnx.ml": 3},
    )
    check = {
        "X": Xc.astype(float).tolist(),
        "p": [round(float(v), 7) for v in clf.predict_proba(Xc)[:, 1]],
    }
    info = {**info, "library": f"scikit-learn {sklearn.__version__}", "check": check}
    onnx.helper.set_model_props(
        onx,
        {
            learned.META_FORMAT: learned.FORMAT,
            learned.META_FEATURES: json.dumps(list(features)),
            learned.META_INFO: json.dumps(info, separators=(",", ":")),
        },
    )
    onx.producer_name = "culvert-vision tools/offline_training.py"
    path.write_bytes(onx.SerializeToString())


def _check_rows(X: np.ndarray, y: np.ndarray, n: int = 6) -> np.ndarray:
    """A few positive and negative training rows to pin the conversion with."""
    pos, neg = np.flatnonzero(y > 0)[:n], np.flatnonzero(y == 0)[:n]
    return X[np.r_[pos, neg]]


def fit(data: list[Path], out_dir: Path) -> None:
    from culvert_vision.perception.offline import CLOSEUP_FEATURES, REGION_FEATURES
    from culvert_vision.perception.offline.learned import (
        MODEL_FILES,
        expected_calibration_error,
        prepare,
        reliability_table,
    )

    parts = [np.load(p) for p in data]
    d = {k: np.concatenate([q[k] for q in parts]) for k in ("Xp", "yp", "gp", "Xa", "ya", "ga")}
    for role, X, y, g, names in (
        ("proposer", d["Xp"], d["yp"], d["gp"], REGION_FEATURES),
        ("assessor", d["Xa"], d["ya"], d["ga"], CLOSEUP_FEATURES),
    ):
        y = np.asarray(y, dtype=np.int64)
        seeds = sorted({int(s) for s in g})
        # Honest figures first: fit on 3/4 of the seeds, report on the rest.
        val = np.isin(g, seeds[::4])
        m = fit_classifier(X[~val], y[~val])
        pv = m.predict_proba(prepare(X[val]))[:, 1]
        ll = float(-np.mean(y[val] * np.log(pv + 1e-9) + (1 - y[val]) * np.log(1 - pv + 1e-9)))
        print(
            f"{role}: {len(y)} samples, {int(y.sum())} positive; validation log loss {ll:.3f}, "
            f"ECE {expected_calibration_error(pv, y[val]):.3f}"
        )
        for thr in (0.05, 0.1, 0.15, 0.2, 0.3, 0.5):
            sel = pv >= thr
            prec = y[val][sel].mean() if sel.any() else float("nan")
            print(
                f"  P >= {thr:.2f}: precision {prec:.2f}"
                f", share of the positives kept {sel[y[val] > 0].mean():.2f}"
            )
        for row in reliability_table(pv, y[val]):
            print(
                f"  P in [{row['lo']:.1f}, {row['hi']:.1f}): n {row['n']:4d}  "
                f"predicted {row['mean_predicted']:.2f}  observed {row['observed']:.2f}"
            )
        model = fit_classifier(X, y)
        rate = float(np.clip(y.mean(), 1e-3, 1 - 1e-3))
        info = {
            "bias": float(np.log(rate / (1 - rate))),  # the base rate's log-odds
            "trained_on": f"generated scenes, seeds {seeds[0]}-{seeds[-1]}",
            "seeds": seeds,
            "n": len(y),
            "estimator": "HistGradientBoostingClassifier",
            "hyper": HYPER,
        }
        path = out_dir / MODEL_FILES[role]
        to_onnx_file(model, names, info, _check_rows(X, y), path)
        print(f"  wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("collect", "fit", "operating-point"))
    ap.add_argument("--data", type=Path, nargs="+", help="training data (.npz; fit: several)")
    ap.add_argument(
        "--dump", type=Path, default=None, help="operating-point: write the per-frame scores here"
    )
    ap.add_argument(
        "--load", type=Path, default=None, help="operating-point: a --dump file, not rendered again"
    )
    ap.add_argument(
        "--seeds",
        type=int,
        nargs=2,
        default=(oc.TRAIN_SEEDS[0], oc.TRAIN_SEEDS[-1]),
        metavar=("FIRST", "LAST"),
        help="collect: the training seeds FIRST-LAST (within offline_common.TRAIN_SEEDS)",
    )
    ap.add_argument(
        "--out-dir",
        type=Path,
        default=Path(__file__).resolve().parents[1] / "src/culvert_vision/perception/offline",
    )
    args = ap.parse_args()
    if args.stage == "operating-point":
        operating_point(list(oc.TUNING_SEEDS), args.dump, args.load)
        return
    if not args.data:
        ap.error(f"{args.stage} needs --data")
    if args.stage == "collect":
        first, last = args.seeds
        seeds = [s for s in oc.TRAIN_SEEDS if first <= s <= last]
        if not seeds or len(args.data) != 1:
            ap.error(f"collect needs one --data file and seeds within {oc.TRAIN_SEEDS}")
        collect(args.data[0], seeds)
    else:
        fit(args.data, args.out_dir)


if __name__ == "__main__":
    main()
