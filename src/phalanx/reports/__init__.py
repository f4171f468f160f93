"""Interactive reports: one self-contained HTML file per result, to zoom, hover and scrub in a
browser with the network off (plotly.js is embedded once, inline).

    px.report("runs/paper-sine/result.nc")      # -> runs/paper-sine/report.html
    px.report("runs/compare-paper-sine")        # a `phalanx compare` folder
    px.report("runs/paper-mc.zarr")             # a sweep store -> STORE/summary/report.html
    px.report("runs/attack")                    # a `phalanx attack` folder
    px.report("runs/detect")                    # a `phalanx detect` folder

Plotly, because it writes one HTML file with everything inline, has frames and sliders for the
formation's time slider, and hover, zoom and linked axes built in: the only page code of our own
is the slider-to-cursor link and the sweep's click-a-run drill-down (templates/report.html.j2).
Long traces are thinned for display only; every number in a table comes from the full data.

The package is `reports`, not `report`: importing a subpackage sets it as an attribute of its
parent, so a `phalanx.report` package would replace the public function `phalanx.report`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import xarray as xr

from .._errors import ResultError

if TYPE_CHECKING:
    from ..analysis._metrics import WindowSpec
    from ..sweep._compare import Comparison

__all__ = ["report"]

REPORT_NAME = "report.html"


def _kind(path: Path) -> str:
    """'run', 'compare', 'sweep', 'attack' or 'detect' for a path, or a ResultError saying
    what it is not."""
    if not path.exists():
        raise ResultError(f"{str(path)!r}: no such file or folder")
    if path.is_file():
        if path.suffix == ".nc":
            return "run"
        raise ResultError(
            f"{str(path)!r}: not a phalanx result (give a result.nc, a `phalanx compare` folder "
            "or a sweep store)"
        )
    if (path / "zarr.json").is_file():
        return "sweep"
    if (path / "metrics.csv").is_file() and (path / "report.md").is_file():
        return "compare"
    if (path / "result.nc").is_file():
        return "run"
    if (path / "report.md").is_file() and any(path.glob("*/attack.nc")):
        return "attack"
    if (path / "detection.nc").is_file():
        return "detect"
    raise ResultError(
        f"{str(path)!r}: a folder of no known kind (a `phalanx compare` folder has metrics.csv "
        "and report.md, a sweep store zarr.json, a run folder result.nc, a `phalanx attack` "
        "folder report.md and KIND/attack.nc, a `phalanx detect` folder detection.nc)"
    )


def _default_out(path: Path, kind: str) -> Path:
    if kind == "sweep":
        return path / "summary" / REPORT_NAME  # beside `phalanx summary`'s figures
    if kind in ("compare", "attack", "detect") or path.is_dir():
        return path / REPORT_NAME
    return path.parent / REPORT_NAME


def report(
    source: str | os.PathLike | xr.Dataset | Comparison,
    out: str | os.PathLike | None = None,
    *,
    window: WindowSpec = None,
) -> Path:
    """Write the interactive HTML report of a result and return its path.

    Args:
        source: a run (`result.nc`, its folder, or the Dataset of `px.simulate` /
            `px.open_result`), a `phalanx compare` folder (or the `px.Comparison`), a
            sweep store (`phalanx sweep --out`), or a `phalanx attack` folder (each
            controller under its found attack, the best sinusoid and the scenario's attack),
            or a `phalanx detect` folder (detection probability, delay, ROC and AUC).
        out: the HTML file. Default: `report.html` beside `result.nc`, in the compare or
            attack folder, in `STORE/summary/`; for an in-memory result, in the current
            folder.
        window: the analysis window of a run's metrics table (as `px.metrics`).

    Raises:
        ResultError: the source does not exist or is not a phalanx result.
    """
    from ._run import attack_report, compare_report, read_compare_folder, run_report
    from ._sweep import sweep_report

    target = None if out is None else Path(out)
    if isinstance(source, xr.Dataset):
        if "run" in source.dims and "time" not in source.dims:
            raise ResultError(
                "a sweep Dataset in memory has no store to replay from: give the store's path"
            )
        return run_report(source, target or Path(REPORT_NAME), "a Dataset in memory", window)
    if all(hasattr(source, a) for a in ("results", "frame", "report_markdown")):
        comparison: Any = source  # a px.Comparison, or anything shaped like one
        return compare_report(
            comparison.results, comparison.frame, comparison.report_markdown,
            target or Path(REPORT_NAME), "a Comparison in memory",
        )  # fmt: skip
    if not isinstance(source, str | os.PathLike):
        raise ResultError(
            f"cannot report a {type(source).__name__}: give a path, a Dataset or a Comparison"
        )
    path = Path(source)
    kind = _kind(path)
    target = target or _default_out(path, kind)
    if kind == "sweep":
        return sweep_report(path, target, str(source))
    if kind == "compare":
        results, frame, markdown = read_compare_folder(path)
        return compare_report(results, frame, markdown, target, str(source))
    if kind == "attack":
        return attack_report(path, target, str(source), window)
    if kind == "detect":
        from ._detect import detect_report

        return detect_report(path, target, str(source))
    import phalanx as px

    nc = path / "result.nc" if path.is_dir() else path
    try:
        ds = px.open_result(nc)
    except ResultError:
        raise
    except Exception as exc:  # h5netcdf/xarray: not NetCDF, or not ours
        why = f"{type(exc).__name__}: {exc}"
        raise ResultError(f"{str(nc)!r}: not a phalanx result ({why})") from None
    return run_report(ds, target, str(source), window)
