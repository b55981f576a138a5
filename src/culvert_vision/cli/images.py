"""CLI commands on labelled photographs: evaluate-images (the crack benchmark's figures for
any folder of photos with masks) and train crack-model (fine-tune the shipped model)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from culvert_vision.cli.common import CrackModelOption, console, print_json, user_errors


def _print_figures(r: dict[str, Any]) -> None:
    c = console()
    c.print(f"segmenter: {r['segmenter']}, {r['images']} images, {r['s_per_mpx']} s per Mpx")
    if "f" in r:
        c.print(
            f"centreline F {r['f']:.3f} (precision {r['precision']:.3f}, recall "
            f"{r['recall']:.3f}, 2 px tolerance); cracks detected in {r['detection']:.0%} of "
            "the cracked images"
        )
        c.print(
            f"width within 30 % of the mask's (across the crack) on "
            f"{r['width_within_30pct']:.0%} of {r['cracks']} cracks (median error "
            f"{r['width_median_rel_error']:.0%}; against 2 x EDT "
            f"{r['width_within_30pct_2edt']:.0%}, 2 x EDT - 1 "
            f"{r['width_within_30pct_2edt_minus_1']:.0%})"
        )
        fc = r["false_cracks"]
        c.print(
            f"crack-free crops: {fc['crops']}, {fc['share_with_crack']:.0%} with a false "
            f"crack, {fc['px_per_mpx']:.0f} px of false crack per Mpx"
        )
    if "boxes" in r:
        b = r["boxes"]
        c.print(
            f"boxes: {b['boxes']}, recall {b['box_recall']}; {b['cracks_found']} cracks found, "
            f"{b['crack_precision']} of them in a box"
        )


def evaluate_images_cmd(
    images: Path = typer.Argument(..., help="folder of photos (jpg, png, tif)"),
    masks: Path | None = typer.Option(
        None, "--masks", help="folder of masks: <stem>.png per photo, nonzero = crack"
    ),
    boxes: Path | None = typer.Option(
        None, "--boxes", help="folder of YOLO box files: <stem>.txt, class 0 = crack"
    ),
    save_predictions: Path | None = typer.Option(
        None, "--save-predictions", help="write OUT/<stem>.png, the crack pixels found"
    ),
    as_json: bool = typer.Option(False, "--json", help="print every figure as JSON"),
    crack_model: str | None = CrackModelOption,
) -> None:
    """Measure the crack finder on your own labelled photos: centreline precision, recall and
    F at 2 px, detection, false cracks on crack-free crops, width against the mask's."""
    from culvert_vision.condition.crackmodel import crack_segmenter
    from culvert_vision.condition.crackscore import (
        IMAGE_SUFFIXES,
        evaluate_images,
        labelled_pairs,
    )
    from culvert_vision.errors import UserError

    with user_errors():
        if masks is None and boxes is None:
            raise UserError("give --masks DIR (crack masks) or --boxes DIR (YOLO boxes)")
        seg = crack_segmenter(crack_model)
        if masks is not None:
            pairs = labelled_pairs(images, masks)
            ims = [p for p, _ in pairs]
            ms: list[Path | None] = [m for _, m in pairs]
        else:
            if not images.is_dir():
                raise UserError(f"images folder {images} does not exist")
            ims = sorted(p for p in images.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            ms = [None] * len(ims)
            if not ims:
                raise UserError(f"no photo (jpg, png, tif) in {images}")
        if boxes is not None and not boxes.is_dir():
            raise UserError(f"boxes folder {boxes} does not exist")
        bx = None if boxes is None else [boxes / f"{p.stem}.txt" for p in ims]
        r = evaluate_images(seg, ims, ms, bx, save_predictions)
    if as_json:
        print_json(r)
        return
    _print_figures(r)
    if save_predictions is not None:
        console().print(f"predictions: {save_predictions}/<stem>.png")


def train_crack_model_cmd(
    images: Path = typer.Option(..., "--images", help="folder of photos"),
    masks: Path = typer.Option(..., "--masks", help="folder of masks (<stem>.png, nonzero)"),
    out: Path = typer.Option(..., "--out", help="the fine-tuned model, FILE.onnx"),
    minutes: float = typer.Option(25.0, "--minutes", help="training time limit"),
    steps: int = typer.Option(2000, "--steps", help="training steps (batches of 12 crops)"),
    holdout_every: int = typer.Option(5, "--holdout-every", help="hold out every Nth photo"),
    base: Path | None = typer.Option(None, "--base", help="start from these weights (.pt)"),
    as_json: bool = typer.Option(False, "--json", help="print the held-out figures as JSON"),
) -> None:
    """Fine-tune the shipped crack model on your own labelled photos (needs the [train]
    extra); prints the benchmark's figures on the held-out photos. Use the result with
    --crack-model FILE.onnx."""
    from culvert_vision.condition.crack_train import fine_tune
    from culvert_vision.errors import InputError

    c = console()
    with user_errors():
        # the user's folders first: a typo is named whether or not the [train] extra is there
        for flag, what, folder in (("--images", "images", images), ("--masks", "masks", masks)):
            if not folder.is_dir():
                raise InputError(f"{flag}: {what} folder {folder} does not exist")
        r = fine_tune(
            images, masks, out, minutes=minutes, steps=steps, holdout_every=holdout_every,
            base=base, log=c.print,
        )  # fmt: skip
    if as_json:
        print_json(r)
        return
    c.print(f"model: {out} (use it with --crack-model {out})")
    c.print("held-out photos:")
    _print_figures(r)


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command("evaluate-images")(evaluate_images_cmd)
    train_app = typer.Typer(help="Train the learned models on your own data.", no_args_is_help=True)
    app.add_typer(train_app, name="train")
    train_app.command("crack-model")(train_crack_model_cmd)
