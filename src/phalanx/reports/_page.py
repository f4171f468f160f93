"""What every report page shares: display decimation, HTML tables, the figures' JSON and the
one Jinja2 template that inlines plotly.js once.

Plotly writes the figures; the page is a template so that the text (findings, scenario,
provenance) is escaped HTML and not strings glued together in Python.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

DISPLAY_POINTS = 1500  # points per displayed trace at most; tables use the full data
PLOTLY_CONFIG = {"displaylogo": False, "responsive": True, "scrollZoom": False}


def decimate(t: np.ndarray, y: np.ndarray, max_points: int | None = None):
    """(t, y) thinned for display to at most `max_points` (default DISPLAY_POINTS) + 2 samples
    by keeping the minimum and the maximum of each of max_points / 2 buckets, so a spike or
    chattering keeps its envelope (plain striding would alias it away). The first and last
    samples are always kept."""
    max_points = DISPLAY_POINTS if max_points is None else max_points
    n = len(t)
    if n <= max_points:
        return t, y
    buckets = max(1, max_points // 2)
    size = -(-n // buckets)
    finite = np.isfinite(y)
    pad = buckets * size - n
    lo = np.concatenate([np.where(finite, y, np.inf), np.full(pad, np.inf)]).reshape(buckets, -1)
    hi = np.concatenate([np.where(finite, y, -np.inf), np.full(pad, -np.inf)])
    offsets = np.arange(buckets) * size
    keep = np.concatenate([
        [0, n - 1], offsets + lo.argmin(axis=1), offsets + hi.reshape(buckets, -1).argmax(axis=1)
    ])  # fmt: skip
    idx = np.unique(keep[keep < n])
    return t[idx], y[idx]


def typed(values: np.ndarray) -> dict:
    """A series as a plotly.js typed array (`{dtype, bdata}`: float32, base64): a third of the
    bytes of decimal JSON, and float32 is beyond any screen's resolution. Display only."""
    data = np.ascontiguousarray(values, dtype="<f4").tobytes()
    return {"dtype": "f4", "bdata": base64.b64encode(data).decode("ascii")}


def number(x: Any, digits: int = 4) -> str:
    """A table cell: `digits` significant digits; '-' for NaN (as the CLI tables print it)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return "-"
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}" if abs(v) >= 1 else f"{v:.{digits}f}"


def exact(x: Any) -> str:
    """The exact value of a cell for its `data-value` attribute (repr of the float)."""
    try:
        return repr(float(x))
    except (TypeError, ValueError):
        return str(x)


def html_table(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str],
    headers: Mapping[str, str] | None = None,
    table_id: str | None = None,
    numeric: Iterable[str] = (),
) -> str:
    """An HTML table. Numeric columns show a rounded value and carry the exact one in
    `data-value`, so the page stays readable and nothing shown is a display approximation
    of something else (tests/report check the attribute against px.metrics)."""
    headers = headers or {}
    numeric = set(numeric)
    out = [f'<table class="data"{f" id={html.escape(table_id)!r}" if table_id else ""}>']
    out.append(
        "<thead><tr>"
        + "".join(f"<th>{html.escape(headers.get(c, c))}</th>" for c in columns)
        + "</tr></thead><tbody>"
    )
    for row in rows:
        cells = []
        for c in columns:
            v = row.get(c, "")
            if c in numeric:
                cells.append(
                    f'<td class="num" data-col="{html.escape(c)}" data-value="{exact(v)}">'
                    f"{html.escape(number(v))}</td>"
                )
            else:
                cells.append(f'<td data-col="{html.escape(c)}">{html.escape(str(v))}</td>')
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def with_unit(name: str, unit: str) -> str:
    """`rms_e1 [m]`; a dimensionless ratio ('1') is labelled `[1]` as the CLI does."""
    return f"{name} [{unit}]" if unit else name


def figure_json(fig) -> str:
    """A figure (a plain dict, or a plotly Figure) as the JSON plotly.js takes."""
    if not isinstance(fig, dict):
        fig = fig.to_plotly_json()
    return json.dumps(_clean(fig), allow_nan=False, separators=(",", ":"))


def json_script(payload: Any) -> str:
    """`payload` as JSON that can sit inside a <script type="application/json">: NaN as null,
    and '</' escaped so no value can close the script element."""
    return json.dumps(_clean(payload), allow_nan=False, separators=(",", ":")).replace("</", "<\\/")


def _clean(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_clean(v) for v in value.tolist()]
    return value


@cache
def _environment():
    import jinja2

    return jinja2.Environment(
        loader=jinja2.PackageLoader("phalanx.reports", "templates"),
        autoescape=jinja2.select_autoescape(default=True, default_for_string=True),
        trim_blocks=True,
        lstrip_blocks=True,
    )


def render(out: Path, **context: Any) -> Path:
    """Write the page: the template with plotly.js inlined once (no network needed)."""
    import markupsafe
    from plotly.offline import get_plotlyjs  # type: ignore[import-untyped]

    from .. import __version__

    context.setdefault("figures", {})
    page = (
        _environment()
        .get_template("report.html.j2")
        .render(
            plotly_js=markupsafe.Markup(get_plotlyjs().replace("</script", "<\\/script")),
            figures_json=markupsafe.Markup(json_script_raw(context["figures"])),
            config_json=markupsafe.Markup(json.dumps(PLOTLY_CONFIG)),
            phalanx_version=__version__,
            **{k: v for k, v in context.items() if k != "figures"},
        )
    )
    from ..io._atomic import OutputError, write_text

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the folder {out.parent}: {exc.strerror or exc}") from None
    return write_text(out, page)  # atomic: an earlier report stays whole until this one is


def json_script_raw(figures: Mapping[str, str]) -> str:
    """{div id: figure JSON} (already serialised by plotly) as one JSON object literal."""
    parts = [f"{json.dumps(k)}:{v.replace('</', '<' + chr(92) + '/')}" for k, v in figures.items()]
    return "{" + ",".join(parts) + "}"


def markup(text: str):
    """Trusted HTML built here (tables) for the template."""
    import markupsafe

    return markupsafe.Markup(text)
