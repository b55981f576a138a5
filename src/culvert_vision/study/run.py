"""Running a rig study: designs x culverts as independent jobs, in local processes or on a
Ray cluster, each finished job appended to ``jobs.jsonl`` in the output folder (fsync'd) so a
killed study resumes where it stopped; then the table (``study.csv``, ``study.json``), the
Pareto fronts and the best design for the target (``study.html``, see ``study.html``).

A job is one rig geometry (designs that differ only in settle time and speed share it: those
change the field time, not what the planner can reach) in one culvert diameter and one
generated scene. Jobs are pure functions of the config, so the local and the Ray runs give
the same table.
"""

from __future__ import annotations

import csv
import functools
import json
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.errors import UserError
from culvert_vision.geometry.rig import Rig
from culvert_vision.study.config import PAPER_DESIGN, Lens, StudyConfig
from culvert_vision.study.evaluate import TIME_KEYS, evaluate_job

JOBS_FILE = "jobs.jsonl"
#: Figures of a design averaged over its culverts, and whether higher is better.
FIGURES: dict[str, bool] = {
    "reachable_share": True,
    "defects_imaged": True,
    "defect_res_median_mm": False,
    "defect_res_p90_mm": False,
    "defect_obl_median_deg": False,
    "tiles_per_defect": False,
    "closeups_per_m": False,
    "field_time_s": False,
    "camera1_share_5mm": True,
}


class StudyError(UserError):
    """A study that cannot run as asked (Ray missing, a checkpoint of another config)."""


def _design_json(d: dict[str, Any]) -> dict[str, Any]:
    out = dict(d)
    lens: Lens = d["lens"]
    out["lens"] = lens.model_dump()
    return out


def _design_of(data: dict[str, Any]) -> dict[str, Any]:
    out = dict(data)
    out["lens"] = Lens(**data["lens"])
    return out


def designs_of(cfg: StudyConfig) -> list[tuple[str, dict[str, Any]]]:
    """(id, design) of every design of the sweep, and of the paper's rig when asked (marked
    ``paper``), ids in sweep order."""
    ds = cfg.sweep.designs()
    paper = {**PAPER_DESIGN}

    def same(a: dict[str, Any], b: dict[str, Any]) -> bool:
        return all(
            (a[k].fx_px, a[k].width_px, a[k].height_px)
            == (b[k].fx_px, b[k].width_px, b[k].height_px)
            if k == "lens"
            else float(a[k]) == float(b[k])
            for k in a
        )

    out = [(f"D{i + 1:03d}", d) for i, d in enumerate(ds)]
    if cfg.include_paper_rig:
        hit = next((i for i, (_, d) in enumerate(out) if same(d, paper)), None)
        if hit is None:
            out.append(("paper", paper))
        else:
            out[hit] = (out[hit][0], {**out[hit][1], "paper": True})
    return out


def _geometry_key(d: dict[str, Any]) -> str:
    g = {k: v for k, v in _design_json(d).items() if k not in (*TIME_KEYS, "paper")}
    return json.dumps(g, sort_keys=True)


def jobs_of(cfg: StudyConfig) -> list[dict[str, Any]]:
    """Every job: a geometry's designs x a diameter x a scene seed, with a stable key."""
    groups: dict[str, list[tuple[str, dict[str, Any]]]] = {}
    for did, d in designs_of(cfg):
        groups.setdefault(_geometry_key(d), []).append((did, d))
    jobs = []
    for gi, members in enumerate(groups.values()):
        for diameter in cfg.diameters_m:
            for s in range(cfg.scenes_per_diameter):
                seed = cfg.seed * 1000 + s
                jobs.append(
                    {
                        "key": f"G{gi + 1:03d}-d{diameter:g}-s{seed}",
                        "design_ids": [did for did, _ in members],
                        "designs": [_design_json(d) for _, d in members],
                        "diameter_m": float(diameter),
                        "scene_seed": seed,
                    }
                )
    return jobs


def run_job(job: dict[str, Any], cfg_json: dict[str, Any]) -> dict[str, Any]:
    """One job (a top-level function: it runs in a worker process or a Ray task)."""
    from culvert_vision.planning._threads import single_blas_thread

    t0 = time.process_time()
    cfg = StudyConfig.model_validate(cfg_json)
    j = {**job, "designs": [_design_of(d) for d in job["designs"]]}
    with single_blas_thread():
        rows = evaluate_job(j, cfg, _base_rig())
    # CPU seconds of the job (the checkpoint's record; not part of the seeded table)
    return {"key": job["key"], "rows": rows, "cpu_s": round(time.process_time() - t0, 3)}


@functools.lru_cache(maxsize=1)
def _base_rig() -> Rig:
    """The shipped rig the designs vary, read once a worker process."""
    from culvert_vision.config.rig import load_rig

    return load_rig()


def read_checkpoint(out: Path, fingerprint: str) -> dict[str, list[dict[str, Any]]]:
    """Finished jobs of an earlier run of the same config (key -> rows); refuses a folder
    that holds another config's study."""
    path = out / JOBS_FILE
    done: dict[str, list[dict[str, Any]]] = {}
    if not path.is_file():
        return done
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a line torn by a kill: that job runs again
        if rec.get("config") is not None:
            if rec["config"] != fingerprint:
                raise StudyError(
                    f"{out} holds a study of another config; use another --out or delete {path}"
                )
            continue
        if "key" in rec and "rows" in rec:
            done[rec["key"]] = rec["rows"]
    return done


def jobs_cpu_s(out: Path) -> list[float]:
    """CPU seconds of each finished job in ``out``'s checkpoint (jobs of older studies, which
    did not record it, are left out)."""
    path = out / JOBS_FILE
    cpu = []
    if path.is_file():
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec.get("cpu_s"), int | float):
                cpu.append(float(rec["cpu_s"]))
    return cpu


def _append(path: Path, rec: dict[str, Any]) -> None:
    with path.open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(rec, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _run_local(
    todo: list[dict[str, Any]],
    cfg_json: dict[str, Any],
    workers: int,
    sink: Callable[[dict[str, Any]], None],
) -> None:
    if workers <= 1:
        for j in todo:
            sink(run_job(j, cfg_json))
        return
    with ProcessPoolExecutor(max_workers=workers) as ex:
        pending = {ex.submit(run_job, j, cfg_json) for j in todo}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                sink(f.result())


def _run_ray(
    todo: list[dict[str, Any]],
    cfg_json: dict[str, Any],
    address: str,
    sink: Callable[[dict[str, Any]], None],
) -> None:
    try:
        import ray
    except ImportError:
        raise StudyError(
            "--ray needs the ray package: pip install 'culvert-vision[study]' (or ray)"
        ) from None
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(run_job)
        refs = [task.remote(j, cfg_json) for j in todo]
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            for r in ready:
                sink(ray.get(r))
    finally:
        ray.shutdown()


def run_study(
    cfg: StudyConfig,
    out: Path,
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    max_jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the study into ``out``; returns the study document (also written as
    study.json, study.csv and study.html). ``max_jobs`` stops after that many new jobs (a
    partial study: the outputs cover what is done)."""
    out.mkdir(parents=True, exist_ok=True)
    cfg_json = cfg.model_dump(mode="json")
    fingerprint = json.dumps(cfg_json, sort_keys=True)
    done = read_checkpoint(out, fingerprint)
    path = out / JOBS_FILE
    if not path.is_file():
        _append(path, {"config": fingerprint})
    jobs = jobs_of(cfg)
    todo = [j for j in jobs if j["key"] not in done]
    if max_jobs is not None:
        todo = todo[:max_jobs]
    total = len(jobs)

    def sink(res: dict[str, Any]) -> None:
        _append(path, res)
        done[res["key"]] = res["rows"]
        if progress:
            progress(len(done), total)

    if todo:
        if ray_address:
            _run_ray(todo, cfg_json, ray_address, sink)
        else:
            _run_local(todo, cfg_json, workers or os.cpu_count() or 1, sink)
    from culvert_vision.study.report import write_outputs

    doc = study_document(cfg, jobs, done)
    write_outputs(doc, out)
    return doc


def study_document(
    cfg: StudyConfig, jobs: list[dict[str, Any]], done: dict[str, list[dict[str, Any]]]
) -> dict[str, Any]:
    """Rows (design x culvert), per-design means, Pareto fronts, the best design for the
    target and the comparison with the paper's rig."""
    designs = dict(designs_of(cfg))
    rows = []
    for j in jobs:
        for did, r in zip(j["design_ids"], done.get(j["key"], []), strict=False):
            rows.append(
                {"design": did, "diameter_m": j["diameter_m"], "scene_seed": j["scene_seed"], **r}
            )
    rows.sort(key=lambda r: (r["design"], r["diameter_m"], r["scene_seed"]))
    per = _per_design(rows, designs)
    fronts = {
        "resolution_vs_time": pareto(per, ("defect_res_median_mm", False), ("field_time_s", False)),
        "coverage_vs_time": pareto(per, ("reachable_share", True), ("field_time_s", False)),
    }
    return {
        "schema": "culvert-vision/rig-study/1",
        "config": cfg.model_dump(mode="json"),
        "jobs": {"total": len(jobs), "done": sum(1 for j in jobs if j["key"] in done)},
        "designs": {did: _design_json(d) for did, d in designs.items()},
        "rows": rows,
        "per_design": per,
        "pareto": fronts,
        "best": best_design(per, cfg),
        "paper": paper_comparison(per),
    }


def _per_design(
    rows: list[dict[str, Any]], designs: dict[str, dict[str, Any]]
) -> list[dict[str, Any]]:
    by: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(r["design"], []).append(r)
    out = []
    for did, rs in by.items():
        d = designs[did]
        rec: dict[str, Any] = {
            "design": did,
            "paper": bool(d.get("paper")) or did == "paper",
            "culverts": len(rs),
            **{k: (d[k].label if k == "lens" else d[k]) for k in d if k != "paper"},
        }
        for k in FIGURES:
            vals = [float(r[k]) for r in rs if r.get(k) is not None]
            rec[k] = float(np.mean(vals)) if vals else None
        out.append(rec)
    return out


def pareto(per: list[dict[str, Any]], a: tuple[str, bool], b: tuple[str, bool]) -> list[str]:
    """Ids of the designs no other design beats on both figures (``(key, higher_is_better)``)."""

    def val(r: dict[str, Any], k: str, hi: bool) -> float:
        v = r.get(k)
        if v is None:
            return float("inf")
        return -float(v) if hi else float(v)

    pts = [(val(r, *a), val(r, *b), r["design"]) for r in per]
    front = []
    for x, y, did in pts:
        if not any((x2 <= x and y2 <= y) and (x2 < x or y2 < y) for x2, y2, _ in pts):
            front.append(did)
    return sorted(front)


def best_design(per: list[dict[str, Any]], cfg: StudyConfig) -> dict[str, Any]:
    """The fastest design that reaches the target's share of the wall at its resolution;
    else the one that reaches most of it (said so)."""
    t = cfg.target
    ok = [r for r in per if (r.get("reachable_share") or 0.0) >= t.min_reachable_share]
    if ok:
        r = min(ok, key=lambda r: (r["field_time_s"], r["design"]))
        why = (
            f"fastest design reaching {t.min_reachable_share:.0%} of the wall at "
            f"<= {t.mm_per_px:g} mm/px"
        )
    elif per:
        r = max(per, key=lambda r: (r.get("reachable_share") or 0.0, -r["field_time_s"]))
        why = (
            f"no design reaches {t.min_reachable_share:.0%} of the wall at <= "
            f"{t.mm_per_px:g} mm/px; this one reaches most"
        )
    else:
        return {"design": None, "why": "no finished jobs"}
    return {"design": r["design"], "why": why, "figures": r}


def paper_comparison(per: list[dict[str, Any]]) -> dict[str, Any]:
    """Designs that reach more of the wall than the paper's rig in no more field time."""
    paper = next((r for r in per if r["paper"]), None)
    if paper is None:
        return {"design": None, "better": [], "text": "the paper's rig was not studied"}
    better = [
        r["design"]
        for r in per
        if not r["paper"]
        and (r["reachable_share"] or 0) > (paper["reachable_share"] or 0) + 1e-9
        and r["field_time_s"] <= paper["field_time_s"] + 1e-9
    ]
    if better:
        text = (
            f"{len(better)} designs reach more of the wall than the paper's rig "
            f"({paper['reachable_share']:.0%}) in no more field time"
        )
    else:
        text = "no design reaches more of the wall than the paper's rig in no more field time"
    return {"design": paper["design"], "better": sorted(better), "text": text}


def write_table(rows: Iterable[dict[str, Any]], path: Path) -> None:
    rows = list(rows)
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
