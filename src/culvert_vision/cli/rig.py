"""``culvert-vision rig show`` and ``culvert-vision fit-culvert``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import typer

from culvert_vision.cli.common import console, print_json, user_errors
from culvert_vision.errors import InputError
from culvert_vision.geometry.rig import Rig, motion_check

RigOption = typer.Option(None, "--rig", help="Rig YAML (default: the shipped Spot rig).")


def load_points(path: Path) -> np.ndarray:
    """Read N x 3 CCF points from a .npy or .csv (comma or whitespace, optional header)."""
    from culvert_vision.config.inputs import load_npy, read_text

    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.suffix.lower() == ".npy":
        pts = load_npy(path, "points")
    elif path.suffix.lower() in (".csv", ".txt"):
        text = read_text(path, "points").strip().splitlines()
        if not text:
            raise InputError(f"points {path} is empty: give N x 3 points (x, y, z), one a line")
        delim = "," if text and "," in text[0] else None
        skip = 0
        if text:
            try:
                [float(v) for v in text[0].replace(",", " ").split()]
            except ValueError:
                skip = 1  # a header line
        try:
            pts = np.loadtxt(path, delimiter=delim, skiprows=skip, ndmin=2)
        except ValueError as exc:
            raise InputError(f"points {path}: not a table of numbers ({exc})") from None
    else:
        raise InputError(f"{path}: unknown points format '{path.suffix}'; use .npy or .csv")
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(
            f"{path}: points must be N x 3 (x, y, z in the CCF), got shape {pts.shape}"
        )
    return pts


def rig_as_dict(rig_path: Path | None) -> dict[str, object]:
    from culvert_vision.config.rig import load_rig

    rig = load_rig(rig_path)
    cams = {}
    for name, cam in (("camera1", rig.camera1), ("camera2", rig.camera2)):
        cams[name] = {k: getattr(cam, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}
    return {
        "name": rig.name,
        **cams,
        "T_S_C1": rig.T_S_C1(0.0).tolist(),
        "T_S_G0": rig.T_S_G(0.0).tolist(),
        "T_G_C2": rig.T_G_C2.tolist(),
        "pan_limits_deg": np.rad2deg(rig.pan_limits_rad).round(9).tolist(),
        "tilt_limits_deg": np.rad2deg(rig.tilt_limits_rad).round(9).tolist(),
        "depth_range_m": list(rig.depth_range_m),
        "body_keepout_G": {
            "min_m": list(rig.body_keepout_G.lo),
            "max_m": list(rig.body_keepout_G.hi),
        },
        "camera1_on_the_move": _motion(rig),
    }


def _motion(rig: Rig) -> dict[str, object]:
    """Camera-1's motion check at the base's speed in a 1.2 m culvert (the mission's own
    check uses the culvert's nominal diameter)."""
    m = motion_check(rig, 0.6)
    return {
        "ok": m.ok,
        "blur_px": round(m.blur_px, 3),
        "shift_mm": round(1e3 * m.shift_m, 2),
        "why": m.reason,
    }


def show_cmd(
    rig: Path | None = RigOption,
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Print the rig: intrinsics, T_S_C1, T_S_G0, T_G_C2 and the gimbal limits."""
    with user_errors():
        d = rig_as_dict(rig)
    if as_json:
        print_json(d)
        return
    c = console()
    c.print(f"[bold]rig[/] {d['name']}")
    for name in ("camera1", "camera2"):
        c.print(f"  {name}: {d[name]}")
    for name in ("T_S_C1", "T_S_G0", "T_G_C2"):
        c.print(f"  {name}:")
        for row in d[name]:  # type: ignore[attr-defined]
            c.print("    " + "  ".join(f"{v:8.3f}" for v in row))
    c.print(f"  pan limits {d['pan_limits_deg']} deg, tilt limits {d['tilt_limits_deg']} deg")
    c.print(f"  camera-1 frames on the move (1.2 m culvert): {d['camera1_on_the_move']}")


def fit_culvert_cmd(
    points: Path = typer.Argument(..., help=".npy or .csv of N x 3 CCF points."),
    tol: float = typer.Option(0.02, "--tol", help="Inlier tolerance in metres."),
    seed: int = typer.Option(0, "--seed"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Fit the culvert's circular section (RANSAC in the y-z plane) to a point cloud."""
    from culvert_vision.config.inputs import check_number
    from culvert_vision.geometry.culvert import CulvertFitError, fit_culvert

    with user_errors(CulvertFitError):
        check_number(tol, "--tol", positive=True, unit="m")
        pts = load_points(points)
        fit = fit_culvert(pts, inlier_tol_m=tol, rng=seed)
    out = {
        "radius_m": fit.circle.radius_m,
        "diameter_m": 2 * fit.circle.radius_m,
        "center_y_m": fit.circle.center_y_m,
        "center_z_m": fit.circle.center_z_m,
        "inliers": fit.n_inliers,
        "points": len(pts),
        "rms_m": fit.rms_m,
        "arc_deg": fit.arc_deg,
    }
    if as_json:
        print_json(out)
    else:
        console().print(
            f"radius {out['radius_m']:.4f} m (diameter {out['diameter_m']:.3f} m), centre "
            f"(y, z) = ({out['center_y_m']:.4f}, {out['center_z_m']:.4f}) m, "
            f"{out['inliers']} of {out['points']} points inliers, "
            f"rms {fit.rms_m * 1000:.1f} mm, arc {fit.arc_deg:.0f} deg"
        )


def study_cmd(
    config: Path = typer.Argument(..., help="Study YAML (see configs/study/example.yaml)."),
    out: Path = typer.Option(..., "--out", help="Folder for study.csv/json/html (resumable)."),
    workers: int | None = typer.Option(
        None, "--workers", help="Local worker processes (default: one per CPU)."
    ),
    ray: str | None = typer.Option(
        None, "--ray", help="Run the jobs on a Ray cluster at this address (ray extra)."
    ),
    max_jobs: int | None = typer.Option(
        None, "--max-jobs", help="Stop after this many new jobs (resume later)."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress lines."),
) -> None:
    """Sweep rig designs over culverts with the real planner: reachable wall share, close-up
    resolution and obliquity, tiles, close-ups per metre, field time; Pareto fronts and the
    best design for the target. Interrupted studies resume from DIR/jobs.jsonl."""
    from culvert_vision.study.config import load_study_config
    from culvert_vision.study.run import jobs_cpu_s, run_study

    with user_errors():
        cfg = load_study_config(config)
        c = console()

        def progress(done: int, total: int) -> None:
            if not quiet:
                c.print(f"  {done}/{total} jobs")

        doc = run_study(
            cfg, out, workers=workers, ray_address=ray, max_jobs=max_jobs, progress=progress
        )
    best = doc["best"]
    c.print(f"[bold]rig study[/] {cfg.name}: {doc['jobs']['done']}/{doc['jobs']['total']} jobs")
    c.print(f"  best for the target: {best.get('design')} ({best.get('why')})")
    c.print(f"  {doc['paper']['text']}")
    cpu = jobs_cpu_s(out)
    if cpu:
        c.print(
            f"  CPU of the jobs: {sum(cpu):.0f} s, median {float(np.median(cpu)):.2f} s a job "
            f"(about {sum(cpu) / max(1, workers or os.cpu_count() or 1) / 60:.1f} min of wall "
            "time on idle cores)"
        )
    c.print(f"  {out / 'study.html'}")


def register(app: typer.Typer) -> None:
    rig_app = typer.Typer(help="The robot's cameras, gimbal and frames.", no_args_is_help=True)
    app.add_typer(rig_app, name="rig")
    rig_app.command("show")(show_cmd)
    rig_app.command("study")(study_cmd)
    app.command("fit-culvert")(fit_culvert_cmd)
