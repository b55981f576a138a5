"""One way to turn data into HTML: Jinja2 templates with autoescaping, for the run report, the
history page and the archive's web pages.

Every value a template prints is escaped unless it is :class:`markupsafe.Markup`, which only our
own drawing code produces (the wall map's SVG, whose texts it escapes itself). A rationale, a
description or a user's comment is data, never markup.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from culvert_vision.report.images import label_hex

if TYPE_CHECKING:
    import jinja2

#: The report's templates; other packages' templates come first so they may override or
#: extend these (``{% extends "base.html.j2" %}``).
REPORT_TEMPLATES = ("culvert_vision.report", "templates")

#: CSS class of the badge of each assessment label.
BADGE_CLASS: dict[str | None, str] = {
    "Confirmed": "b-conf",
    "Partially Confirmed": "b-part",
    "Not Confirmed": "b-not",
    None: "b-none",
}


def fmt(v: float | None, nd: int = 2, unit: str = "") -> str:
    """A number with ``nd`` decimals and a unit, '–' when unknown or not finite."""
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:.{nd}f}{unit}"


def duration(s: float | None) -> str:
    """Seconds as 'H h MM min' or 'M min SS s', '–' when unknown."""
    if s is None or not math.isfinite(s):
        return "–"
    s = round(s)
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {sec:02d} s"


def badge_class(label: str | None) -> str:
    return BADGE_CLASS.get(label, "b-none")


def _finalize(value: Any) -> Any:
    """Every printed value goes through :func:`html.escape` (quotes included), the escaping the
    report has always used; None prints as nothing. Markup (a macro's output, our drawing
    code's SVG) passes as it is."""
    if hasattr(value, "__html__"):
        return value
    from markupsafe import Markup

    return Markup("" if value is None else html.escape(str(value), quote=True))


def make_environment(packages: Sequence[tuple[str, str]] = ()) -> jinja2.Environment:
    """A Jinja2 environment over ``packages`` (package, folder) and then the report's own
    templates, escaping every ``.j2`` / ``.html`` template. Undefined names are errors, so a
    typo in a template fails a test instead of printing nothing."""
    try:
        import jinja2
    except ImportError as exc:  # a core dependency; a broken install is worth a clear word
        raise ImportError("jinja2 is missing: pip install 'jinja2>=3.1'") from exc
    loader = jinja2.ChoiceLoader(
        [jinja2.PackageLoader(pkg, folder) for pkg, folder in (*packages, REPORT_TEMPLATES)]
    )
    env = jinja2.Environment(
        loader=loader,
        autoescape=jinja2.select_autoescape(
            enabled_extensions=("html", "j2", "svg"), default_for_string=True, default=True
        ),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        finalize=_finalize,
    )
    env.filters.update(fmt=fmt, duration=duration, label_hex=label_hex, badge_class=badge_class)
    return env


def render(env: jinja2.Environment, name: str, **context: Any) -> str:
    """Render template ``name`` with ``context``."""
    return env.get_template(name).render(**context)
