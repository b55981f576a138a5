"""CLI commands of the mission area: ``inspect`` and ``demo`` (filled in by the mission issue)."""

from __future__ import annotations

import typer

from culvert_vision.cli.common import console


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""

    @app.command("demo")
    def demo(out: str = typer.Option("runs", "--out", help="Folder for run folders.")) -> None:
        """Run what exists of the pipeline on synthetic data and say what it did."""
        import numpy as np

        from culvert_vision.config.rig import load_rig
        from culvert_vision.geometry.culvert import fit_culvert, wall_point
        from culvert_vision.geometry.culvert import CulvertCircle

        del out
        c = console()
        rig = load_rig()
        truth = CulvertCircle(0.6, 0.0, -0.15)
        rng = np.random.default_rng(0)
        pts = wall_point(rng.uniform(0, 10, 2000), rng.uniform(0, 2 * np.pi, 2000), truth)
        fit = fit_culvert(pts + rng.normal(0, 0.005, pts.shape), rng=0)
        c.print(f"rig {rig.name}: camera-1 {rig.camera1.width}x{rig.camera1.height}, "
                f"camera-2 {rig.camera2.width}x{rig.camera2.height}")
        c.print(f"fitted a synthetic 1.2 m culvert: diameter {2 * fit.radius_m:.3f} m, "
                f"{fit.n_inliers} inliers. The simulated mission is not built yet (issue 6).")
