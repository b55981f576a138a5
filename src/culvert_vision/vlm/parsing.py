"""Turn what vision-language models really answer into valid ROIs, or a typed failure.

Box formats (``box_format``), all normalised here to [x_min, y_min, x_max, y_max] in [0, 1]:

=============  ===========================================================================
normalized     JSON boxes x first in 0-1 (our ``proposal-v1``)
percent        JSON boxes x first in 0-100 (the paper's prompt)
permille       JSON boxes x first in 0-1000
pixels         JSON boxes x first in pixels of the image as sent
qwen2.5        ``{"bbox_2d": [x1, y1, x2, y2]}`` in pixels of the image as the Qwen2.5-VL
               processor resized it (see :func:`culvert_vision.vlm.images.smart_resize`: resize
               on the client so that this is the image as sent)
qwen3          ``bbox_2d`` relative 0-1000 (Qwen3-VL)
gemini         ``{"box_2d": [ymin, xmin, ymax, xmax]}`` 0-1000, y first
moondream      ``{"objects": [{"x_min", "y_min", "x_max", "y_max"}]}`` 0-1
paligemma      ``<locYYYY><locXXXX><locYYYY><locXXXX> label ;`` bins 0-1023, y first
florence2      ``{"<OD>": {"bboxes": [[x1, y1, x2, y2]], "labels": [...]}}`` pixels as sent
=============  ===========================================================================

``auto`` decides from the answer's keys, the model's name and the values, and records the
decision and why in ``meta``. Repairs are warnings on each ROI; what was dropped is listed in
``meta["dropped"]``. A refusal, a truncated answer with nothing whole in it, and text with no
answer in it are typed failures: never a silent empty list.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from culvert_vision.core.ports import (
    ASSESSMENT_LABELS,
    AssessmentLabel,
    FailureKind,
    RoiProposal,
    VlmFailure,
)

BoxFormat = Literal[
    "auto",
    "normalized",
    "percent",
    "permille",
    "pixels",
    "qwen2.5",
    "qwen3",
    "gemini",
    "moondream",
    "paligemma",
    "florence2",
]
BOX_FORMATS: tuple[str, ...] = get_args(BoxFormat)

# Coordinate scale and axis order of each concrete format.
_SCALE: dict[str, str] = {
    "normalized": "unit",
    "percent": "percent",
    "permille": "permille",
    "pixels": "pixels",
    "qwen2.5": "pixels",
    "qwen3": "permille",
    "gemini": "permille",
    "moondream": "unit",
    "paligemma": "bins1024",
    "florence2": "pixels",
}
_Y_FIRST = frozenset({"gemini", "paligemma"})

_BOX_KEYS = (
    "bbox",
    "box",
    "bbox_2d",
    "box_2d",
    "bounding_box",
    "boundingbox",
    "coordinates",
    "bbox_norm",
)
_LIST_KEYS = (
    "rois",
    "regions",
    "objects",
    "detections",
    "boxes",
    "results",
    "items",
    "proposals",
    "regions_of_interest",
    "answer",
    "output",
)
_REASON_KEYS = ("reason", "rationale", "description", "explanation", "label", "caption", "text")
_PROB_KEYS = ("probability", "follow_up_probability", "followup_probability", "prob", "p")
_CONF_KEYS = ("confidence", "score", "conf")
_CORNER_KEYS = (
    ("x_min", "y_min", "x_max", "y_max"),
    ("xmin", "ymin", "xmax", "ymax"),
    ("x1", "y1", "x2", "y2"),
    ("left", "top", "right", "bottom"),
)
_LOC_RE = re.compile(r"((?:<loc\d{4}>){4})\s*([^;<]*)")
_REFUSAL_RE = re.compile(
    r"\b(i\s*(?:'m|am)\s+(?:sorry|unable|not able)|i\s+can(?:not|'t|’t)|i\s+won(?:'t|’t)|"
    r"unable to (?:help|assist|comply)|can(?:not|'t) (?:help|assist) with)",
    re.IGNORECASE,
)


@dataclass(frozen=True)
class ParsedProposals:
    """What :func:`parse_proposals` made of an answer."""

    rois: tuple[RoiProposal, ...]
    box_format: str | None  # the format decided (auto) or given
    failure: VlmFailure | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def truncated(self) -> bool:
        return bool(self.meta.get("truncated"))


# -- finding the JSON in an answer --------------------------------------------------------------
_FENCE_RE = re.compile(r"```(?:json|JSON|javascript|js)?\s*\n?(.*?)(?:```|\Z)", re.DOTALL)


def strip_fences(text: str) -> str:
    """The inside of the first ``` fence (a fence cut off by truncation counts), else text."""
    m = _FENCE_RE.search(text)
    return m.group(1) if m and m.group(1).strip() else text


def find_json(text: str) -> tuple[Any, bool, int]:
    """The first JSON value in ``text`` (after stripping a fence; prose around is ignored).

    Returns ``(value, complete, start)``: ``complete`` is False when a value starts but never
    ends (a truncated answer); value is None then. ``start`` is where it starts (-1: none).
    """
    body = strip_fences(text)
    dec = json.JSONDecoder()
    for m in re.finditer(r"[\[{]", body):
        i = m.start()
        try:
            value, _ = dec.raw_decode(body, i)
        except json.JSONDecodeError:
            # A value that starts and never closes is a cut-off answer; one that closes but is
            # not JSON is prose in brackets: look further.
            if not _closes(body, i):
                return None, False, i
            continue
        if isinstance(value, dict) or (
            isinstance(value, list) and all(isinstance(v, dict | list) for v in value)
        ):
            return value, True, i
    return None, True, -1


def _closes(s: str, i: int) -> bool:
    """Whether the bracket at ``i`` is balanced somewhere later (strings skipped)."""
    depth, in_str, esc = 0, False, False
    for ch in s[i:]:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
            continue
        if ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
            if depth == 0:
                return True
    return False


def salvage_items(text: str, start: int = 0) -> list[dict[str, Any]]:
    """Whole item objects of a truncated answer: every complete ``{...}`` after ``start`` that
    holds a box, in order; the cut-off last one is left out."""
    body = strip_fences(text)
    dec = json.JSONDecoder()
    out: list[dict[str, Any]] = []
    i = start + 1
    while True:
        j = body.find("{", i)
        if j < 0:
            break
        try:
            value, end = dec.raw_decode(body, j)
        except json.JSONDecodeError:
            i = j + 1
            continue
        if isinstance(value, dict) and _item_box(value) is not None:
            out.append(value)
            i = end
        else:
            i = j + 1
    return out


# -- items and boxes ------------------------------------------------------------------------------
def _item_box(item: dict[str, Any]) -> tuple[str, Any] | None:
    """(key, raw box) of an item, or None."""
    low = {str(k).lower(): k for k in item}
    for k in _BOX_KEYS:
        if k in low:
            return k, item[low[k]]
    for keys in _CORNER_KEYS:
        if all(c in low for c in keys):
            return keys[0], [item[low[c]] for c in keys]
    return None


def _items_of(value: Any) -> tuple[list[Any], str | None]:
    """(items, structure hint) from a parsed JSON value; hint 'florence2' or 'moondream'."""
    if isinstance(value, list):
        return value, None
    if not isinstance(value, dict):
        return [], None
    low = {str(k).lower(): k for k in value}
    od = value.get("<OD>", value.get("<od>"))
    if isinstance(od, dict):
        value, low = od, {str(k).lower(): k for k in od}
    if "bboxes" in low and isinstance(value[low["bboxes"]], list):
        boxes = value[low["bboxes"]]
        labels = value.get(low.get("labels", ""), []) or []
        items = [
            {"bbox": b, "label": labels[i] if i < len(labels) else None}
            for i, b in enumerate(boxes)
        ]
        return items, "florence2"
    if "objects" in low and isinstance(value[low["objects"]], list):
        objs = value[low["objects"]]
        if objs and all(isinstance(o, dict) and "x_min" in o for o in objs):
            return objs, "moondream"
        return objs, None
    for k in _LIST_KEYS:
        if k in low and isinstance(value[low[k]], list):
            return value[low[k]], None
    if _item_box(value) is not None:
        return [value], None
    return [], None


def _num(v: Any) -> float | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int | float):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v.strip().rstrip("%"))
        except ValueError:
            return None
    return None


def _coords(raw: Any) -> list[float] | None:
    if isinstance(raw, dict):
        low = {str(k).lower(): v for k, v in raw.items()}
        for keys in _CORNER_KEYS:
            if all(c in low for c in keys):
                raw = [low[c] for c in keys]
                break
        else:
            if all(c in low for c in ("x", "y", "width", "height")):
                xywh = [_num(low[c]) for c in ("x", "y", "width", "height")]
                if any(v is None for v in xywh):
                    return None
                x, y, w, h = (float(v) for v in xywh if v is not None)
                return [x, y, x + w, y + h]
            return None
    if isinstance(raw, str):
        raw = re.findall(r"-?\d+(?:\.\d+)?(?:[eE]-?\d+)?", raw)
    if not isinstance(raw, list | tuple):
        return None
    if len(raw) == 1 and isinstance(raw[0], list | tuple):  # [[x0, y0, x1, y1]]
        raw = raw[0]
    if len(raw) != 4:
        return None
    vals = [_num(v) for v in raw]
    if any(v is None for v in vals):
        return None
    return [float(v) for v in vals]  # type: ignore[arg-type]


def model_hint(model: str | None) -> str | None:
    m = (model or "").lower()
    if "qwen3" in m:
        return "qwen3"
    if "qwen2.5" in m or "qwen2_5" in m or "qwen2-vl" in m or "qwen2vl" in m or "qwen-vl" in m:
        return "qwen2.5"
    if "gemini" in m:
        return "gemini"
    if "paligemma" in m:
        return "paligemma"
    if "florence" in m:
        return "florence2"
    if "moondream" in m:
        return "moondream"
    return None


def decide_format(
    box_key: str | None,
    structure: str | None,
    coords: list[list[float]],
    *,
    model: str | None,
    expected: str | None,
    image_size: tuple[int, int] | None,
) -> tuple[str, str]:
    """(format, why) for an answer in ``auto`` mode."""
    hint = model_hint(model)
    vmax = max((abs(v) for c in coords for v in c), default=0.0)
    if structure in ("florence2", "moondream"):
        return structure, f"answer has the {structure} structure"
    if box_key == "box_2d":
        return "gemini", "'box_2d' key (Gemini: y first, 0-1000)"
    if box_key == "bbox_2d":
        if hint in ("qwen3", "qwen2.5"):
            return hint, f"'bbox_2d' key and model name '{model}'"
        if vmax > 1000.5:
            return "qwen2.5", "'bbox_2d' with values above 1000: Qwen2.5-VL pixels"
        if image_size and vmax > max(image_size) * 1.02:
            return "qwen3", "'bbox_2d' with values beyond the image as sent: Qwen3-VL 0-1000"
        return "qwen2.5", "'bbox_2d' without a telling model name: assumed Qwen2.5-VL pixels"
    if box_key == "x_min" and vmax <= 1.001:
        return "moondream", "x_min..y_max keys in 0-1"
    # Generic keys: the prompt's scale if the values fit it, else the values decide.
    if expected == "percent" and 1.001 < vmax <= 110.0:
        return "percent", "values fit the 0-100 scale the prompt asked for"
    flat = [abs(v) for c in coords for v in c]
    if 1.001 < vmax <= 2.0 and sum(v <= 1.0 for v in flat) >= 0.75 * len(flat):
        return "normalized", "values within 0-1 but for a few past the edge"
    if vmax <= 1.001:
        why = "values within 0-1"
        if expected == "percent":
            why += " although the prompt asked for 0-100"
        return "normalized", why
    if vmax <= 100.5:
        return "percent", "values within 0-100"
    if vmax <= 1000.5 and not (image_size and max(image_size) <= 1000 and vmax <= max(image_size)):
        return "permille", "values within 0-1000"
    return "pixels", "values beyond 0-1000 or within the image as sent: pixels"


def to_unit_box(coords: list[float], fmt: str, image_size: tuple[int, int] | None) -> list[float]:
    """Native box of format ``fmt`` -> [x0, y0, x1, y1] on the unit scale (not yet repaired)."""
    a, b, c, d = coords
    x0, y0, x1, y1 = (b, a, d, c) if fmt in _Y_FIRST else (a, b, c, d)
    scale = _SCALE[fmt]
    if scale == "unit":
        return [x0, y0, x1, y1]
    if scale == "percent":
        return [x0 / 100, y0 / 100, x1 / 100, y1 / 100]
    if scale == "permille":
        return [x0 / 1000, y0 / 1000, x1 / 1000, y1 / 1000]
    if scale == "bins1024":
        return [x0 / 1024, y0 / 1024, x1 / 1024, y1 / 1024]
    if image_size is None:
        raise ValueError(
            f"box format '{fmt}' is in pixels: the size of the image as sent is needed"
        )
    w, h = image_size
    return [x0 / w, y0 / h, x1 / w, y1 / h]


def from_unit_box(
    box: list[float] | tuple[float, ...], fmt: str, image_size: tuple[int, int] | None
) -> list[float]:
    """Inverse of :func:`to_unit_box` (for tests and for writing answers in a native format)."""
    x0, y0, x1, y1 = box
    scale = _SCALE[fmt]
    if scale == "unit":
        f = (1.0, 1.0)
    elif scale == "percent":
        f = (100.0, 100.0)
    elif scale == "permille":
        f = (1000.0, 1000.0)
    elif scale == "bins1024":
        f = (1024.0, 1024.0)
    else:
        if image_size is None:
            raise ValueError(f"box format '{fmt}' is in pixels: the image size is needed")
        f = (float(image_size[0]), float(image_size[1]))
    xs0, ys0, xs1, ys1 = x0 * f[0], y0 * f[1], x1 * f[0], y1 * f[1]
    return [ys0, xs0, ys1, xs1] if fmt in _Y_FIRST else [xs0, ys0, xs1, ys1]


def _iou(a: list[float], b: list[float]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _first(item: dict[str, Any], keys: tuple[str, ...]) -> Any:
    low = {str(k).lower(): k for k in item}
    for k in keys:
        if k in low and item[low[k]] is not None:
            return item[low[k]]
    return None


def parse_paligemma(text: str) -> list[dict[str, Any]]:
    """``<loc..><loc..><loc..><loc..> label ;`` segments -> items (box y first, bins 0-1023)."""
    items = []
    for m in _LOC_RE.finditer(text):
        bins = [float(v) for v in re.findall(r"<loc(\d{4})>", m.group(1))]
        label = m.group(2).strip() or None
        items.append({"bbox": bins, "label": label})
    return items


# -- the parser: named stages ----------------------------------------------------------------------
class _Failed(Exception):
    """A stage found the answer unusable: ends :func:`parse_proposals` with this failure."""

    def __init__(self, kind: FailureKind, message: str, box_format: str | None = None) -> None:
        super().__init__(message)
        self.failure = VlmFailure(kind, message)
        self.box_format = box_format


@dataclass
class _Candidate:
    """One box on its way from the answer to a :class:`RoiProposal` (repairs in ``warnings``)."""

    box: list[float]
    reason: str
    prob: float | None
    conf: float | None
    label: str | None
    warnings: list[str]
    index: int
    native: list[float]
    merged_reasons: list[str] = field(default_factory=list)


def _extract_items(
    text: str, box_format: str, finish_reason: str | None, meta: dict[str, Any]
) -> tuple[list[Any], str | None]:
    """Stage 1: the answer's region items and the JSON structure they came in. A truncated
    answer keeps its whole items; a refusal, no JSON, or JSON without a list of regions fails."""
    truncated = finish_reason == "length"
    structure: str | None = None
    if box_format == "paligemma" or (box_format == "auto" and _LOC_RE.search(text)):
        items: list[Any] = parse_paligemma(text)
        structure = "paligemma"
    else:
        value, complete, start = find_json(text)
        if not complete:
            truncated = True
            items = salvage_items(text, start)
            meta["salvaged_items"] = len(items)
        elif value is None:
            if _REFUSAL_RE.search(text):
                raise _Failed("refusal", f"the model refused: {text.strip()[:300]}")
            raise _Failed(
                "unparseable", f"no JSON and no box tokens in the answer: {text.strip()[:200]!r}"
            )
        else:
            items, structure = _items_of(value)
            if not items and not (isinstance(value, list) or _has_empty_list(value)):
                raise _Failed(
                    "schema",
                    f"the answer's JSON holds no list of regions: {json.dumps(value)[:200]}",
                )
    if truncated:
        meta["truncated"] = True
        if not items:
            if finish_reason != "length" and not _REFUSAL_RE.search(text):
                raise _Failed(
                    "unparseable",
                    f"unbalanced JSON and nothing whole in it: {text.strip()[:200]!r}",
                )
            raise _Failed(
                "truncated",
                "the answer was cut off before any region was complete; raise max_output_tokens",
            )
    return items, structure


def _gather_coords(
    items: list[Any], dropped: list[dict[str, Any]]
) -> list[tuple[dict[str, Any], list[float], str | None]]:
    """Stage 2: (item, its 4 raw numbers, the key they were under) per usable item; the rest
    go to ``dropped`` with the reason."""
    parsed: list[tuple[dict[str, Any], list[float], str | None]] = []
    for i, it in enumerate(items):
        if not isinstance(it, dict):
            c = _coords(it)  # a bare box list
            if c is None:
                dropped.append(
                    {"index": i, "reason": f"item is not an object or a box: {str(it)[:60]}"}
                )
                continue
            parsed.append(({}, c, "bbox"))
            continue
        kb = _item_box(it)
        if kb is None:
            dropped.append({"index": i, "reason": "item has no box"})
            continue
        c = _coords(kb[1])
        if c is None:
            dropped.append({"index": i, "reason": f"box is not 4 numbers: {str(kb[1])[:60]}"})
            continue
        parsed.append((it, c, kb[0]))
    return parsed


def _choose_format(
    box_format: str,
    structure: str | None,
    parsed: list[tuple[dict[str, Any], list[float], str | None]],
    *,
    model: str | None,
    expected_scale: str | None,
    image_size: tuple[int, int] | None,
    meta: dict[str, Any],
) -> str:
    """Stage 3: the concrete box format (``auto`` decided, and why, in ``meta``)."""
    fmt = box_format
    if box_format == "auto":
        if structure == "paligemma":
            fmt, why = "paligemma", "<loc> tokens"
        else:
            keys = {k for _, _, k in parsed}
            key = next((k for k in ("box_2d", "bbox_2d", "x_min") if k in keys), None)
            fmt, why = decide_format(
                key,
                structure,
                [c for _, c, _ in parsed],
                model=model,
                expected=expected_scale,
                image_size=image_size,
            )
        meta["box_format_reason"] = why
    if _SCALE[fmt] == "pixels" and image_size is None:
        raise _Failed(
            "other",
            f"box format '{fmt}' is in pixels but the size of the image as sent is unknown",
            fmt,
        )
    return fmt


def _to_candidates(
    parsed: list[tuple[dict[str, Any], list[float], str | None]],
    fmt: str,
    image_size: tuple[int, int] | None,
    min_side: float,
    dropped: list[dict[str, Any]],
) -> list[_Candidate]:
    """Stage 4: boxes to [0, 1] x first, corners ordered, clamped to the image; boxes outside
    the image, with NaN or under ``min_side`` go to ``dropped``."""
    cands: list[_Candidate] = []
    for idx, (it, c, _) in enumerate(parsed):
        warns: list[str] = []
        if not all(math.isfinite(v) for v in c):
            dropped.append({"index": idx, "reason": "box holds NaN or inf"})
            continue
        x0, y0, x1, y1 = to_unit_box(c, fmt, image_size)
        if x0 > x1:
            x0, x1 = x1, x0
            warns.append("swapped x corners")
        if y0 > y1:
            y0, y1 = y1, y0
            warns.append("swapped y corners")
        if x1 <= 0 or y1 <= 0 or x0 >= 1 or y0 >= 1:
            dropped.append({"index": idx, "reason": "box lies wholly outside the image", "box": c})
            continue
        if x0 < 0 or y0 < 0 or x1 > 1 or y1 > 1:
            x0, y0, x1, y1 = max(x0, 0.0), max(y0, 0.0), min(x1, 1.0), min(y1, 1.0)
            warns.append("clamped to the image")
        if x1 - x0 < min_side or y1 - y0 < min_side:
            dropped.append({"index": idx, "reason": "zero-area box", "box": c})
            continue
        reason = _first(it, _REASON_KEYS)
        label = _first(it, ("label", "category", "class", "name"))
        cands.append(
            _Candidate(
                box=[x0, y0, x1, y1],
                reason=str(reason).strip() if reason is not None else "",
                prob=_num(_first(it, _PROB_KEYS)),
                conf=_num(_first(it, _CONF_KEYS)),
                label=str(label) if label is not None else None,
                warnings=warns,
                index=idx,
                native=c,
            )
        )
    return cands


def _repair_scores(cands: list[_Candidate], expect_confidence: bool) -> None:
    """Stage 5: probabilities and confidences given in percent, out of range or missing."""
    for fld, name in (("prob", "follow-up probability"), ("conf", "confidence")):
        vals = [v for cd in cands if (v := getattr(cd, fld)) is not None]
        if vals and 1.0 < max(vals) <= 100.0:
            for cd in cands:
                if getattr(cd, fld) is not None:
                    setattr(cd, fld, getattr(cd, fld) / 100.0)
                    cd.warnings.append(f"{name} given in percent: divided by 100")
        for cd in cands:
            v = getattr(cd, fld)
            if v is not None and (not math.isfinite(v) or v < 0 or v > 1):
                setattr(cd, fld, min(max(v, 0.0), 1.0) if math.isfinite(v) else None)
                cd.warnings.append(f"{name} {v} outside 0-1: clamped")
    for cd in cands:
        if not cd.reason:
            cd.warnings.append("missing reason")
        if cd.conf is None and expect_confidence:
            cd.warnings.append("missing confidence")


def _merge_duplicates(cands: list[_Candidate], duplicate_iou: float) -> list[_Candidate]:
    """Stage 6: boxes overlapping by IoU >= ``duplicate_iou`` merge into the more probable
    one (probabilities add, the higher confidence stays); answer order is kept."""
    merged: list[_Candidate] = []
    for cd in sorted(cands, key=lambda e: -(e.prob if e.prob is not None else -1)):
        dup = next((m for m in merged if _iou(m.box, cd.box) >= duplicate_iou), None)
        if dup is None:
            merged.append(cd)
            continue
        iou = _iou(dup.box, cd.box)
        if cd.prob is not None:
            dup.prob = (dup.prob or 0.0) + cd.prob
        if cd.conf is not None:
            dup.conf = max(dup.conf or 0.0, cd.conf)
        dup.warnings.append(f"merged a duplicate box (IoU {iou:.2f}, item {cd.index})")
        if cd.reason and cd.reason != dup.reason:
            dup.merged_reasons.append(cd.reason)
    merged.sort(key=lambda e: e.index)
    return merged


def _normalise_follow_up(cands: list[_Candidate]) -> list[float]:
    """Stage 7: follow-up probabilities, the missing ones filled (from the confidence, else
    an equal share of what is left), made to sum to 1 over the frame."""
    missing = [cd for cd in cands if cd.prob is None]
    if missing:
        known = sum(cd.prob for cd in cands if cd.prob is not None)
        share = max(1.0 - known, 0.0) / len(missing) if known < 1.0 else 0.0
        for cd in missing:
            if cd.conf is not None:
                cd.prob = cd.conf
            else:
                cd.prob = share if share > 0 else 1.0 / len(cands)
            cd.warnings.append("missing follow-up probability")
    probs = [float(cd.prob or 0.0) for cd in cands]
    total = sum(probs)
    if total <= 0:
        for cd in cands:
            cd.warnings.append("follow-up probabilities were all zero: shared equally")
        return [1.0 / len(cands)] * len(cands)
    if abs(total - 1.0) > 0.005:
        for cd in cands:
            cd.warnings.append(f"follow-up probabilities summed to {total:.3g}: renormalised")
    return [p / total for p in probs]


def _proposal(cd: _Candidate, prob: float, fmt: str) -> RoiProposal:
    return RoiProposal(
        box=(cd.box[0], cd.box[1], cd.box[2], cd.box[3]),
        rationale=cd.reason,
        follow_up_probability=prob,
        confidence=cd.conf,
        label=cd.label,
        warnings=tuple(dict.fromkeys(cd.warnings)),
        extra={"native_box": cd.native, "box_format": fmt}
        | ({"merged_reasons": cd.merged_reasons} if cd.merged_reasons else {}),
    )


def parse_proposals(
    text: str | None,
    *,
    box_format: str = "auto",
    image_size: tuple[int, int] | None = None,
    model: str | None = None,
    expected_scale: str | None = None,
    expect_confidence: bool = False,
    finish_reason: str | None = None,
    min_side: float = 0.004,
    duplicate_iou: float = 0.85,
) -> ParsedProposals:
    """Parse a model's proposal answer (see the module docstring).

    ``image_size`` (width, height) of the image *as sent* (pixel formats need it);
    ``expected_scale`` what the prompt asked for ('normalized' or 'percent');
    ``expect_confidence`` whether a missing confidence is a repair worth a warning;
    ``finish_reason`` 'length' marks a truncated answer. Boxes with a side under ``min_side``
    (fraction of the image) after clamping are dropped; boxes overlapping by IoU >=
    ``duplicate_iou`` are merged.

    Stages: extract the items, gather their coordinates, choose the box format, convert and
    repair the boxes, repair the scores, merge duplicates, normalise the follow-up
    probabilities. A stage that finds the answer unusable ends it with a typed failure.
    """
    if box_format not in BOX_FORMATS:
        raise ValueError(
            f"unknown box format '{box_format}'; choose one of {', '.join(BOX_FORMATS)}"
        )
    meta: dict[str, Any] = {}
    if text is None or not text.strip():
        kind: FailureKind = "truncated" if finish_reason == "length" else "empty"
        return ParsedProposals((), None, VlmFailure(kind, "the model returned no text"), meta)
    dropped: list[dict[str, Any]] = []
    try:
        items, structure = _extract_items(text, box_format, finish_reason, meta)
        parsed = _gather_coords(items, dropped)
        if not parsed and not dropped:
            meta["note"] = "the model proposed no regions"
            return ParsedProposals((), box_format if box_format != "auto" else None, None, meta)
        fmt = _choose_format(
            box_format,
            structure,
            parsed,
            model=model,
            expected_scale=expected_scale,
            image_size=image_size,
            meta=meta,
        )
        cands = _to_candidates(parsed, fmt, image_size, min_side, dropped)
        if dropped:
            meta["dropped"] = dropped
        if not cands:
            raise _Failed(
                "empty",
                "every box in the answer was unusable: "
                + "; ".join(d["reason"] for d in dropped)[:300],
                fmt,
            )
    except _Failed as f:
        return ParsedProposals((), f.box_format, f.failure, meta)
    _repair_scores(cands, expect_confidence)
    merged = _merge_duplicates(cands, duplicate_iou)
    probs = _normalise_follow_up(merged)
    rois = tuple(_proposal(cd, p, fmt) for cd, p in zip(merged, probs, strict=True))
    return ParsedProposals(rois, fmt, None, meta)


def _has_empty_list(value: Any) -> bool:
    if not isinstance(value, dict):
        return False
    low = {str(k).lower(): v for k, v in value.items()}
    return any(k in low and low[k] == [] for k in (*_LIST_KEYS, "bboxes"))


# -- assessment -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParsedAssessment:
    label: AssessmentLabel | None
    description: str
    rationale: str | None
    failure: VlmFailure | None = None
    warnings: tuple[str, ...] = ()


def normalise_label(text: Any) -> AssessmentLabel | None:
    """'partially_confirmed', 'CONFIRMED', 'Not confirmed.' ... -> the canonical label."""
    if not isinstance(text, str):
        return None
    t = re.sub(r"[\s_\-]+", " ", text.strip().lower()).strip(" .!\"'")
    table: dict[str, AssessmentLabel] = {
        "confirmed": "Confirmed",
        "yes": "Confirmed",
        "supported": "Confirmed",
        "partially confirmed": "Partially Confirmed",
        "partial": "Partially Confirmed",
        "partly confirmed": "Partially Confirmed",
        "partially supported": "Partially Confirmed",
        "not confirmed": "Not Confirmed",
        "unconfirmed": "Not Confirmed",
        "no": "Not Confirmed",
        "rejected": "Not Confirmed",
        "not supported": "Not Confirmed",
    }
    return table.get(t)


def parse_assessment(text: str | None, *, finish_reason: str | None = None) -> ParsedAssessment:
    """Parse an assessment answer: JSON with a label (tolerant keys and spellings), or, failing
    that, a label phrase in the text (recorded as a warning)."""
    if text is None or not text.strip():
        kind: FailureKind = "truncated" if finish_reason == "length" else "empty"
        return ParsedAssessment(None, "", None, VlmFailure(kind, "the model returned no text"))
    value, complete, _ = find_json(text)
    warns: list[str] = []
    if isinstance(value, list) and value and isinstance(value[0], dict):
        value = value[0]
        warns.append("answer was a list: took its first item")
    if isinstance(value, dict):
        raw_label = _first(value, ("label", "result", "verdict", "status", "assessment"))
        label = normalise_label(raw_label)
        desc = _first(
            value, ("description", "defect_description", "summary", "reason", "explanation")
        )
        rat = _first(value, ("rationale", "hypothesis", "original_rationale"))
        if label is None:
            return ParsedAssessment(
                None,
                str(desc or ""),
                str(rat) if rat else None,
                VlmFailure(
                    "schema", f"label {raw_label!r} is not one of {', '.join(ASSESSMENT_LABELS)}"
                ),
            )
        if not desc:
            warns.append("missing description")
        return ParsedAssessment(
            label, str(desc or "").strip(), str(rat) if rat else None, None, tuple(warns)
        )
    if not complete or finish_reason == "length":
        return ParsedAssessment(
            None,
            "",
            None,
            VlmFailure(
                "truncated", "the answer was cut off before the label; raise max_output_tokens"
            ),
        )
    low = text.lower()
    phrases: tuple[tuple[str, AssessmentLabel], ...] = (
        ("partially confirmed", "Partially Confirmed"),
        ("not confirmed", "Not Confirmed"),
        ("confirmed", "Confirmed"),
    )
    for phrase, label_ in phrases:
        if phrase in low:
            return ParsedAssessment(
                label_,
                text.strip().splitlines()[-1][:300],
                None,
                None,
                ("no JSON in the answer: label read from the text",),
            )
    if _REFUSAL_RE.search(text):
        return ParsedAssessment(
            None, "", None, VlmFailure("refusal", f"the model refused: {text.strip()[:300]}")
        )
    return ParsedAssessment(
        None, "", None, VlmFailure("unparseable", f"no label in the answer: {text.strip()[:200]!r}")
    )


__all__ = [
    "BOX_FORMATS",
    "ParsedAssessment",
    "ParsedProposals",
    "decide_format",
    "find_json",
    "from_unit_box",
    "normalise_label",
    "parse_assessment",
    "parse_paligemma",
    "parse_proposals",
    "salvage_items",
    "strip_fences",
    "to_unit_box",
]
