"""``culvert-vision propose`` and ``culvert-vision assess``: one image (or close-ups) through a
proposer or assessor backend, printed as parsed, repaired ROIs or a verdict."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.markup import escape

from culvert_vision.cli.common import console, print_json, user_errors
from culvert_vision.config.inputs import load_npy, load_rgb
from culvert_vision.errors import EXIT_USER_ERROR, InputError, VlmAnswerError

_VLM_HELP = "Backend: offline (default, no network), openai, openai-compatible, sim-oracle, replay."


def load_depth(path: Path, size: tuple[int, int]) -> np.ndarray:
    """Depth registered to the image: a .npy of metres (NaN where unknown) or a 16-bit PNG
    of millimetres (0 = unknown), as stereo cameras write it. Returns float32 metres (H, W)."""
    if not path.exists():
        raise InputError(f"--depth {path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        d = load_npy(path, "--depth").astype(np.float32)
    elif suffix == ".png":
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(path) as im:
                raw = np.asarray(im)
        except (UnidentifiedImageError, OSError, ValueError) as exc:
            raise InputError(f"--depth {path} cannot be decoded as a PNG ({exc})") from None
        if raw.dtype not in (np.uint16, np.int32) and im.mode not in ("I;16", "I;16B", "I"):
            raise InputError(
                f"{path}: a depth PNG must be 16-bit millimetres, got mode {im.mode}; "
                "save depth as uint16 mm or as a .npy of float32 metres"
            )
        d = raw.astype(np.float32) / 1000.0
        d[raw == 0] = np.nan
    else:
        raise InputError(
            f"{path}: unknown depth format '{suffix}'; use .npy (float32 m) or .png (uint16 mm)"
        )
    d = np.squeeze(d)
    if d.ndim != 2:
        raise InputError(f"{path}: depth must be one channel (H, W), got shape {d.shape}")
    if (d.shape[1], d.shape[0]) != size:
        raise InputError(
            f"{path}: depth is {d.shape[1]} x {d.shape[0]} but the image is {size[0]} x {size[1]}; "
            "register the depth to the image (same size) first"
        )
    return d


def _parse_options(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p in pairs:
        if "=" not in p:
            raise InputError(
                f"--option '{p}' must be KEY=VALUE (VALUE is read as JSON if it parses)"
            )
        k, v = p.split("=", 1)
        try:
            out[k.strip().replace("-", "_")] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip().replace("-", "_")] = v
    return out


#: The flags of ``propose``/``assess`` that set a backend option, by option name.
_FLAGS = {
    "model": "--model",
    "base_url": "--base-url",
    "prompt": "--prompt",
    "box_format": "--box-format",
    "timeout_s": "--timeout",
    "scene": "--scene",
    "run_dir": "--run-dir",
}


def backend_options(
    backend: str,
    *,
    model: str | None,
    base_url: str | None,
    prompt: str | None,
    box_format: str | None,
    timeout_s: float | None,
    scene: str | None,
    run_dir: Path | None,
    extra: list[str],
) -> dict[str, Any]:
    """The options of ``make_proposer``/``make_assessor`` from the CLI flags; a flag the
    backend does not take (its ``cli_options`` in the registry) is an error naming the
    backends that do."""
    from culvert_vision.app.vlm import refuse_flags, vlm_backend
    from culvert_vision.config.inputs import check_number

    vlm_backend(backend)  # an unknown backend first, with its suggestion
    check_number(timeout_s, "--timeout", positive=True, unit="s")
    opts = _parse_options(extra)
    flags = {
        "model": model,
        "base_url": base_url,
        "prompt": prompt,
        "box_format": box_format,
        "timeout_s": timeout_s,
        "scene": scene,
        "run_dir": run_dir,
    }
    given = {k: v for k, v in flags.items() if v is not None}
    refuse_flags(backend, given, _FLAGS)
    opts.update(given)
    return opts


def _roi_json(r: Any) -> dict[str, Any]:
    return {
        "box": list(r.box),
        "confidence": r.confidence,
        "rationale": r.rationale,
        "follow_up_probability": r.follow_up_probability,
        "warnings": list(r.warnings),
    }


def _answer_json(res: Any) -> dict[str, Any]:
    """What every answer's record holds: who answered, with which prompt, and its failure."""
    return {
        "backend": res.backend,
        "model": res.model,
        "prompt": res.prompt,
        "failure": None
        if res.failure is None
        else {"kind": res.failure.kind, "message": res.failure.message},
    }


def proposal_json(res: Any) -> dict[str, Any]:
    """The ``propose --json`` record of a ProposalResult."""
    return {
        **_answer_json(res),
        "box_format": res.box_format,
        "rois": [_roi_json(r) for r in res.rois],
    }


def camera1_frame(image: Path, depth: Path | None, rig: Path | None) -> Any:
    """A camera-1 frame of an image file (and its registered depth), the rig's camera-1
    intrinsics scaled to the image's size, at x = 0."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.core.observation import Camera1Frame

    rgb = load_rgb(image)
    H, W = rgb.shape[:2]
    d = load_depth(depth, (W, H)) if depth is not None else None
    r = load_rig(rig)
    cam = r.camera1 if (r.camera1.width, r.camera1.height) == (W, H) else r.camera1.scaled(W, H)
    return Camera1Frame(rgb=rgb, depth=d, camera=cam, T_S_C1=r.T_S_C1(0.0), x_m=0.0, stamp_s=0.0)


def closeup_frame(path: Path, rig: Any) -> Any:
    """A camera-2 close-up of an image file at the gimbal's neutral pose, x = 0."""
    from culvert_vision.core.observation import Camera2Frame

    rgb = load_rgb(path)
    H, W = rgb.shape[:2]
    c2 = rig.camera2
    cam = c2 if (c2.width, c2.height) == (W, H) else c2.scaled(W, H)
    T = rig.T_S_C2(0.0, 0.0, 0.0)
    return Camera2Frame(
        rgb=rgb, camera=cam, pan_rad=0.0, tilt_rad=0.0, x_m=0.0, T_S_C2=T, stamp_s=0.0
    )


def parse_box(box: str) -> tuple[float, float, float, float]:
    """``x0,y0,x1,y1`` in 0-1 with x0 < x1 and y0 < y1."""
    try:
        vals = [float(v) for v in box.replace(" ", "").split(",")]
    except ValueError:
        vals = []
    if (
        len(vals) != 4
        or not all(0 <= v <= 1 for v in vals)
        or vals[0] >= vals[2]
        or vals[1] >= vals[3]
    ):
        raise InputError(f"--box must be x0,y0,x1,y1 in 0-1 with x0 < x1 and y0 < y1, got {box}")
    return (vals[0], vals[1], vals[2], vals[3])


def assessment_json(res: Any) -> dict[str, Any]:
    """The ``assess --json`` record of an AssessmentResult."""
    return {**_answer_json(res), "label": res.label, "description": res.description}


def answer_failed(failure: dict[str, Any] | None, as_json: bool) -> None:
    """A VLM answer that could not be used is the user's to fix (a key, a model, a prompt):
    exit code 2, with one message, or with the JSON (which names it) as the only output."""
    if failure is None:
        return
    if as_json:
        raise typer.Exit(EXIT_USER_ERROR)
    with user_errors():
        raise VlmAnswerError(f"the VLM's answer failed ({failure['kind']}): {failure['message']}")


def _print_assessment(res: Any) -> None:
    c = console()
    c.print(f"[bold]{res.backend}[/] {res.model or ''} prompt={res.prompt} ({res.latency_s:.2f} s)")
    if res.failure is None:
        c.print(f"[bold]{res.label}[/]: {res.description}")


def propose_cmd(
    image: Path = typer.Argument(..., help="Camera-1 image (PNG/JPEG)."),
    depth: Path | None = typer.Option(
        None,
        "--depth",
        help="Registered depth: .npy float32 metres (NaN unknown) or 16-bit PNG mm.",
    ),
    rig: Path | None = typer.Option(
        None, "--rig", help="Rig YAML (camera-1 intrinsics; default: shipped)."
    ),
    vlm: str = typer.Option("offline", "--vlm", help=_VLM_HELP),
    model: str | None = typer.Option(None, "--model", help="Model name (openai default: gpt-5)."),
    base_url: str | None = typer.Option(
        None, "--base-url", help="Server URL for openai-compatible."
    ),
    prompt: str | None = typer.Option(
        None, "--prompt", help="Prompt name or YAML path (default proposal-v1)."
    ),
    box_format: str | None = typer.Option(
        None,
        "--box-format",
        help="auto|normalized|percent|permille|pixels|qwen2.5|qwen3|gemini|moondream|paligemma|florence2",
    ),
    timeout_s: float | None = typer.Option(None, "--timeout", help="Seconds per HTTP attempt."),
    scene: str | None = typer.Option(None, "--scene", help="Scene for --vlm sim-oracle."),
    run_dir: Path | None = typer.Option(
        None, "--run-dir", help="Earlier mission for --vlm replay."
    ),
    option: list[str] = typer.Option([], "--option", "-o", help="Other backend option KEY=VALUE."),
    fallback: bool = typer.Option(
        False, "--fallback", help="On a VLM failure, answer with the offline proposer."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Propose regions of interest in one camera-1 image."""
    from culvert_vision.app.vlm import make_proposer

    with user_errors():
        frame = camera1_frame(image, depth, rig)
        opts = backend_options(
            vlm,
            model=model,
            base_url=base_url,
            prompt=prompt,
            box_format=box_format,
            timeout_s=timeout_s,
            scene=scene,
            run_dir=run_dir,
            extra=option,
        )
        proposer = make_proposer(vlm, **opts)
    res = proposer.propose(frame)
    out = proposal_json(res)
    if fallback and res.failure is not None and res.backend != "offline":
        from culvert_vision.perception.offline import OfflineProposer

        first = out
        out = proposal_json(OfflineProposer().propose(frame))
        out["fallback_from"] = {k: first[k] for k in ("backend", "model", "prompt", "failure")}
    if as_json:
        print_json(out)
    else:
        _print_proposals(out, res.latency_s)
    answer_failed(out["failure"], as_json)


def assess_cmd(
    closeups: list[Path] = typer.Argument(..., help="Camera-2 close-up image(s) of one ROI."),
    hypothesis: str = typer.Option(
        ..., "--hypothesis", help="The ROI's rationale to confirm or reject."
    ),
    box: str | None = typer.Option(
        None, "--box", help="The ROI's box x0,y0,x1,y1 in 0-1 of --frame."
    ),
    frame_path: Path | None = typer.Option(
        None, "--frame", help="The camera-1 image the ROI came from."
    ),
    rig: Path | None = typer.Option(None, "--rig", help="Rig YAML (default: shipped)."),
    vlm: str = typer.Option("offline", "--vlm", help=_VLM_HELP),
    model: str | None = typer.Option(None, "--model"),
    base_url: str | None = typer.Option(None, "--base-url"),
    prompt: str | None = typer.Option(
        None, "--prompt", help="Prompt name or YAML path (assessment-v1)."
    ),
    timeout_s: float | None = typer.Option(None, "--timeout", help="Seconds per HTTP attempt."),
    scene: str | None = typer.Option(None, "--scene"),
    run_dir: Path | None = typer.Option(None, "--run-dir"),
    option: list[str] = typer.Option([], "--option", "-o", help="Other backend option KEY=VALUE."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Confirm or reject a hypothesis from its close-ups."""
    from culvert_vision.app.vlm import make_assessor
    from culvert_vision.config.rig import load_rig
    from culvert_vision.core.ports import RoiProposal

    with user_errors():
        r = load_rig(rig)
        frames = [closeup_frame(p, r) for p in closeups]
        b = (0.0, 0.0, 1.0, 1.0) if box is None else parse_box(box)
        frame = None if frame_path is None else camera1_frame(frame_path, None, rig)
        opts = backend_options(
            vlm,
            model=model,
            base_url=base_url,
            prompt=prompt,
            box_format=None,
            timeout_s=timeout_s,
            scene=scene,
            run_dir=run_dir,
            extra=option,
        )
        assessor = make_assessor(vlm, **opts)
    hyp = RoiProposal(box=b, rationale=hypothesis, follow_up_probability=1.0)
    res = assessor.assess(hyp, frames, frame)
    out = assessment_json(res)
    if as_json:
        print_json(out)
    else:
        _print_assessment(res)
    answer_failed(out["failure"], as_json)


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command("propose")(propose_cmd)
    app.command("assess")(assess_cmd)


def _print_proposals(out: dict[str, Any], latency_s: float) -> None:
    from rich.table import Table

    c = console()
    c.print(
        f"[bold]{out['backend']}[/] {out['model'] or ''} prompt={out['prompt']} "
        f"box_format={out['box_format']} ({latency_s:.2f} s)"
    )
    if "fallback_from" in out:
        f = out["fallback_from"]
        c.print(
            "[yellow]"
            + escape(f"{f['backend']} failed ({f['failure']['kind']}: {f['failure']['message']}); ")
            + "offline fallback below[/]"
        )
    if out["failure"] is not None:
        return  # answer_failed says it
    if not out["rois"]:
        c.print("no regions proposed")
        return
    t = Table("#", "box (0-1)", "p", "conf", "rationale", "repairs")
    for i, r in enumerate(out["rois"]):
        conf = "-" if r["confidence"] is None else f"{r['confidence']:.2f}"
        t.add_row(
            str(i + 1),
            " ".join(f"{v:.3f}" for v in r["box"]),
            f"{r['follow_up_probability']:.2f}",
            conf,
            r["rationale"],
            "; ".join(r["warnings"]),
        )
    c.print(t)
