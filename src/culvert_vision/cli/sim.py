"""``culvert-vision sim``: render the simulated culvert and list its scenes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from culvert_vision.cli.common import console, print_json, to_jsonable, user_errors
from culvert_vision.errors import InputError

SceneOption = typer.Option("smoke", "--scene", help="Shipped scene name or a scene YAML file.")


def _write_frame(out: Path, frame: Any, scene: Any, extra: dict[str, Any]) -> dict[str, Any]:
    """rgb.png, depth (.npy float32 m, 16-bit mm PNG, 0 = none), mask (.npy int16, .png),
    overlay.png and truth.json. Returns what truth.json holds."""
    import numpy as np
    from PIL import Image

    from culvert_vision.sim.scene import scene_truth

    out.mkdir(parents=True, exist_ok=True)
    Image.fromarray(frame.rgb).save(out / "rgb.png")
    mask = np.asarray(frame.truth["defect_mask"], dtype=np.int16)
    np.save(out / "mask.npy", mask)
    Image.fromarray(np.clip(mask, 0, 255).astype(np.uint8)).save(out / "mask.png")
    # A quick look: defects tinted over the image, one colour per id.
    palette = (np.random.default_rng(7).uniform(60, 255, (len(scene.defects) + 1, 3))).astype(
        np.uint8
    )
    over = frame.rgb.copy()
    sel = mask > 0
    over[sel] = (0.5 * over[sel] + 0.5 * palette[mask[sel]]).astype(np.uint8)
    Image.fromarray(over).save(out / "overlay.png")
    files = ["rgb.png", "mask.npy", "mask.png", "overlay.png"]
    depth = getattr(frame, "depth", None)
    if depth is not None:
        np.save(out / "depth.npy", depth.astype(np.float32))
        mm = np.where(np.isfinite(depth), np.clip(depth * 1000.0, 0, 65535), 0).astype(np.uint16)
        Image.fromarray(mm).save(out / "depth_mm.png")
        files += ["depth.npy", "depth_mm.png"]
    T = frame.T_S_C1 if hasattr(frame, "T_S_C1") else frame.T_S_C2
    cam = frame.camera
    truth = {
        **scene_truth(scene),
        "frame": {
            **extra,
            "x_m": frame.x_m,
            "x_true_m": frame.truth.get("x_true_m"),
            "stamp_s": frame.stamp_s,
            "intrinsics": {k: getattr(cam, k) for k in ("width", "height", "fx", "fy", "cx", "cy")},
            "T_S_C": T,
            "mask_ids": {str(i + 1): d.id for i, d in enumerate(scene.defects)},
            "pixel_counts": frame.truth.get("pixel_counts", {}),
            "lights": frame.truth.get("lights"),
        },
        "files": [*files, "truth.json"],
    }
    (out / "truth.json").write_text(json.dumps(to_jsonable(truth), indent=2) + "\n")
    return truth


def scenes_cmd(
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """List the shipped scenes."""
    from culvert_vision.sim.scene import list_scenes, load_scene

    rows: list[dict[str, Any]] = []
    for name in list_scenes():
        sc = load_scene(name)
        rows.append(
            {
                "name": name,
                "length_m": sc.length_m,
                "diameter_m": 2 * sc.radius_m,
                "materials": [s.material for s in sc.sections],
                "defects": len(sc.defects),
                "description": sc.config.description,
            }
        )
    if as_json:
        print_json(rows)
        return
    c = console()
    for r in rows:
        c.print(
            f"[bold]{r['name']}[/]: {r['length_m']:g} m x {r['diameter_m']:g} m, "
            f"{' / '.join(r['materials'])}, {r['defects']} defects - {r['description']}"
        )


def defects_cmd(scene: str = SceneOption) -> None:
    """List a scene's ground-truth defects."""
    from culvert_vision.sim.scene import describe_defect, load_scene

    with user_errors():
        sc = load_scene(scene)
    for d in sc.defects:
        console().print(describe_defect(d) + (f" ({d.note})" if d.note else ""))


def render_cmd(
    out: Path = typer.Option(..., "--out", help="Folder for the images and truth.json."),
    scene: str = SceneOption,
    x: float = typer.Option(0.0, "--x", help="Robot (gimbal) position along the culvert, m."),
    camera: int = typer.Option(
        1, "--camera", help="1: proposal camera (RGB + depth); 2: close-up."
    ),
    pan_deg: float = typer.Option(0.0, "--pan", help="Camera-2 pan, deg (+ turns left)."),
    tilt_deg: float = typer.Option(0.0, "--tilt", help="Camera-2 tilt, deg (+ turns down)."),
    aim: str | None = typer.Option(
        None, "--aim", help="Camera-2: aim at this defect id (sets x, pan, tilt by geometry)."
    ),
    seed: int = typer.Option(0, "--seed"),
    rig_path: Path | None = typer.Option(None, "--rig", help="Rig YAML (default: shipped)."),
    noise: bool = typer.Option(True, "--noise/--no-noise", help="Sensor and depth noise."),
) -> None:
    """Render one frame of a scene and write rgb.png, depth, the defect mask and truth.json."""
    import numpy as np

    from culvert_vision.config.rig import load_rig
    from culvert_vision.sim.aim import view_defect
    from culvert_vision.sim.robot import make_sim_robot
    from culvert_vision.sim.scene import load_scene

    with user_errors(KeyError):
        if camera not in (1, 2):
            raise InputError(f"--camera must be 1 or 2, got {camera}")
        sc = load_scene(scene)
        rig = load_rig(rig_path)
        pan, tilt = float(np.deg2rad(pan_deg)), float(np.deg2rad(tilt_deg))
        if aim is not None:
            camera = 2
            pan, tilt, x = view_defect(rig, sc, sc.defect(aim))
        if not -1.0 <= x <= sc.length_m + 1.0:
            raise InputError(f"--x {x} is outside the culvert (0 to {sc.length_m} m)")
        robot = make_sim_robot(
            sc,
            rig,
            seed=seed,
            odometry_drift_per_m=0.0,
            stop_error_m=0.0,
            sensor_noise=noise,
            depth_noise=noise,
            start_x_m=x,
        )
        robot.connect()
        robot.lights.set_flood(True)
        if camera == 1:
            frame: Any = robot.camera1.capture()
            extra: dict[str, Any] = {"camera": 1}
        else:
            cmd = robot.pan_tilt.command(pan, tilt)
            if cmd.clamped:
                console().print(
                    f"[yellow]pan/tilt clamped to {np.rad2deg(cmd.pan_rad):.1f}, "
                    f"{np.rad2deg(cmd.tilt_rad):.1f} deg[/]"
                )
            robot.lights.set_inspection(True)
            frame = robot.camera2.capture()
            extra = {
                "camera": 2,
                "pan_deg": float(np.rad2deg(cmd.pan_rad)),
                "tilt_deg": float(np.rad2deg(cmd.tilt_rad)),
            }
        truth = _write_frame(out, frame, sc, extra)
    counts = truth["frame"]["pixel_counts"]
    seen = ", ".join(f"{k} ({v} px)" for k, v in counts.items()) or "none"
    console().print(f"wrote {out}/ ({', '.join(truth['files'])}); defects in view: {seen}")


def age_cmd(
    scene: str = typer.Argument(..., help="Shipped scene name or a scene YAML file."),
    months: float = typer.Option(12.0, "--months", help="How much later, in months."),
    seed: int = typer.Option(0, "--seed", help="Seed of the drawn rates and new defects."),
    out: Path = typer.Option(..., "--out", help="Scene YAML to write (never overwritten)."),
    offset_m: float | None = typer.Option(
        None, "--odometry-offset", help="Second run's odometry offset, m (robot key)."
    ),
    scale_error: float | None = typer.Option(
        None, "--odometry-scale-error", help="Second run's odometry scale error (0.005: 0.5 %)."
    ),
    texture_seed: int = typer.Option(
        0, "--texture-seed", help="Seed the earlier inspection flew with (its wall texture)."
    ),
) -> None:
    """Write the same culvert MONTHS later: defects grown, repaired, new (ids kept)."""
    from culvert_vision.config.loader import load_model
    from culvert_vision.sim.aging import age_scene
    from culvert_vision.sim.scene import SceneConfig, scene_config_yaml, scene_path

    with user_errors(ValueError):
        if out.exists():
            raise InputError(f"{out} exists; give a new --out file (scenes are never overwritten)")
        cfg = load_model(scene_path(scene), SceneConfig)
        aged = age_scene(
            cfg,
            months=months,
            seed=seed,
            odometry_offset_m=offset_m,
            odometry_scale_error=scale_error,
            texture_seed=texture_seed,
        )
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(scene_config_yaml(aged))
    a = aged.aged_from or {}
    console().print(
        f"wrote {out}: {cfg.name} {months:g} months later; repaired {a.get('repaired')}, "
        f"new {a.get('new')}, odometry offset {aged.robot.odometry_offset_m} m, "
        f"scale error {aged.robot.odometry_scale_error}"
    )


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    sim_app = typer.Typer(help="The simulated culvert: scenes and renders.", no_args_is_help=True)
    app.add_typer(sim_app, name="sim")
    sim_app.command("scenes")(scenes_cmd)
    sim_app.command("defects")(defects_cmd)
    sim_app.command("render")(render_cmd)
    sim_app.command("age")(age_cmd)
