"""Fit the learned stages of the offline proposer and assessor on generated scenes.

Training data come only from generated scenes of the training seeds (``offline_common.
TRAIN_SEEDS``; never ``culvert-110`` nor the benchmark's held-out seeds):

- proposer: every candidate region of camera-1 frames every 5 m (offset per seed), with its
  measurements (``offline.region_features``) and whether its wall patch, placed as the mission
  places it, matches a true defect (the evaluation's rule);
- assessor: camera-2 close-ups (a quarter of full resolution) aimed at the proposer's top
  candidates, with the close-up's measurements (``offline.closeup_features``) and the same
  label.

Stages: ``collect`` (renders; a few minutes on one core), ``fit`` (seconds). ``fit`` writes
the model files into the package (``src/culvert_vision/perception/offline_*_model.json``):
the only thing this script writes into the repository.

Run: .venv/bin/python tools/offline_training.py collect --data /tmp/offline-train.npz
     .venv/bin/python tools/offline_training.py fit --data /tmp/offline-train.npz
(here, not in benchmarks/: ``make bench`` runs every script there)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import offline_common as oc

CLOSEUPS_PER_FRAME = 5
HYPER = {"n_trees": 80, "depth": 3, "learning_rate": 0.1, "min_leaf": 10}


def collect(data: Path, seeds: list[int]) -> None:
    from culvert_vision.config.rig import load_rig
    from culvert_vision.perception.offline import (
        OfflineAssessor,
        OfflineConfig,
        analyse,
        region_features,
    )

    cand_cfg = OfflineConfig(select=False)  # every candidate, as the learned stage sees them
    assessor = OfflineAssessor(learned=False)
    rig0 = load_rig()
    Xp, yp, gp, Xa, ya, ga = [], [], [], [], [], []
    t0 = time.perf_counter()
    for seed in seeds:
        scene = oc.scene_for(f"generated:{seed}")
        defects, ids = oc.truth_patches(scene)
        robot, rig = oc.make_robot(scene, rig0, seed)
        xs = np.arange((seed % 4) * 1.25, scene.length_m - 1.0, 5.0)
        for f in list(oc.frames(robot, xs)):
            cam = f.camera
            anomalies, _ = analyse(f.rgb, f.depth, cam, f.T_S_C1, config=cand_cfg)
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


def fit(data: Path, out_dir: Path) -> None:
    from culvert_vision.perception.offline import CLOSEUP_FEATURES, REGION_FEATURES
    from culvert_vision.perception.offline_learned import (
        MODEL_FILES,
        fit_boosted_trees,
        reliability_table,
    )

    d = np.load(data)
    for role, X, y, g, names in (
        ("proposer", d["Xp"], d["yp"], d["gp"], REGION_FEATURES),
        ("assessor", d["Xa"], d["ya"], d["ga"], CLOSEUP_FEATURES),
    ):
        seeds = sorted({int(s) for s in g})
        # Honest figures first: fit on 3/4 of the seeds, report on the rest.
        val = np.isin(g, seeds[::4])
        m = fit_boosted_trees(X[~val], y[~val], names, **HYPER)
        pv = m.predict_proba(X[val])
        ll = float(-np.mean(y[val] * np.log(pv + 1e-9) + (1 - y[val]) * np.log(1 - pv + 1e-9)))
        print(f"{role}: {len(y)} samples, {int(y.sum())} positive; validation log loss {ll:.3f}")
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
        model = fit_boosted_trees(
            X,
            y,
            names,
            **HYPER,
            meta={"trained_on": f"generated scenes, seeds {seeds[0]}-{seeds[-1]}", "n": len(y)},
        )
        path = out_dir / MODEL_FILES[role]
        path.write_text(json.dumps(model.to_dict(), separators=(",", ":")) + "\n")
        print(f"  wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("collect", "fit"))
    ap.add_argument("--data", type=Path, required=True, help="the training data (.npz)")
    ap.add_argument("--seeds", type=int, default=len(oc.TRAIN_SEEDS), help="how many seeds")
    ap.add_argument(
        "--out-dir",
        type=Path,
        default=Path(__file__).resolve().parents[1] / "src/culvert_vision/perception",
    )
    args = ap.parse_args()
    if args.stage == "collect":
        collect(args.data, list(oc.TRAIN_SEEDS)[: args.seeds])
    else:
        fit(args.data, args.out_dir)


if __name__ == "__main__":
    main()
