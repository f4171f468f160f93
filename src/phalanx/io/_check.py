"""What a file must be before phalanx reads it as a result, checked from its first bytes and
its NetCDF metadata only (h5netcdf: neither the data nor xarray are loaded, so a command
refuses a wrong file at once). `open_result` (io/_results.py) runs these checks, then reads
the data and checks what only the values show.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._errors import ResultError
from ._folder import check_result_file
from ._variables import VARIABLES

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
NETCDF3_SIGNATURES = (b"CDF\x01", b"CDF\x02", b"CDF\x05")
# what a phalanx result holds (docs/results.md), checked by open_result before any reader
# relies on it: name -> dims
REQUIRED: dict[str, tuple[str, ...]] = {
    **{v.name: ("time", *v.dims) for v in VARIABLES if not v.optional},
    "leader": ("robot",),
    "sensor_offset": ("robot",),
}
COORDS = ("time", "robot", "wheel", "channel")


def check_file(path: Path) -> None:
    """Refuse, with a ResultError naming what is wrong, a file that is not a complete phalanx
    result: missing, a folder, not NetCDF-4, not written by phalanx, a variable or dimension
    missing, no time sample or no follower, or not the file its folder's manifest lists."""
    name = repr(str(path))
    if path.is_dir():
        inside = " (the result in it is result.nc)" if (path / "result.nc").is_file() else ""
        raise ResultError(f"{name} is a folder, not a phalanx result file{inside}")
    if not path.is_file():
        raise ResultError(f"{name}: no such result file")
    try:
        with open(path, "rb") as f:
            head = f.read(8)
        check_result_file(path)
    except OSError as exc:
        raise ResultError(f"{name} cannot be read: {exc.strerror or exc}") from None
    if not head:
        raise ResultError(f"{name} is not a phalanx result: the file is empty")
    if head.startswith(NETCDF3_SIGNATURES):
        raise ResultError(
            f"{name} is not a phalanx result: it is a NetCDF-3 file (phalanx writes NetCDF-4)"
        )
    if head != HDF5_SIGNATURE:
        raise ResultError(f"{name} is not a phalanx result: not a NetCDF-4 (HDF5) file")
    _check_layout(path, name)


def _check_layout(path: Path, name: str) -> None:
    """The variables and dimensions every reader relies on, read from the file's metadata
    only (h5netcdf, no data, no xarray)."""
    import h5netcdf  # type: ignore[import-untyped]

    try:
        with h5netcdf.File(path, "r") as f:
            attrs = dict(f.attrs)
            sizes = {str(k): int(d.size) for k, d in f.dimensions.items()}
            dims = {str(k): tuple(v.dimensions) for k, v in f.variables.items()}
            kinds = {str(k): np.dtype(v.dtype).kind for k, v in f.variables.items()}
    except Exception as exc:  # HDF5 reports damage in many exception types
        raise ResultError(
            f"{name} is not a phalanx result: not a readable NetCDF-4 file "
            f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"
        ) from None
    if "phalanx_version" not in attrs:
        raise ResultError(
            f"{name} is not a phalanx result: a NetCDF file not written by phalanx "
            "(it has no phalanx_version attribute)"
        )
    missing = [v for v in (*COORDS, *REQUIRED) if v not in dims]
    if missing:
        raise ResultError(
            f"{name} is not a complete phalanx result: it has no {_names('variable', missing)}"
        )
    wrong = [v for v, d in REQUIRED.items() if dims[v] != d]
    if wrong:
        v = wrong[0]
        raise ResultError(
            f"{name} is not a phalanx result: variable {v} has dimensions {dims[v]}, "
            f"not {REQUIRED[v]}"
        )
    numeric = [v for v in REQUIRED if kinds[v] not in "fiu"]
    if numeric:
        raise ResultError(
            f"{name} is not a phalanx result: {_names('variable', numeric)} not numbers"
        )
    if sizes.get("time", 0) == 0:
        raise ResultError(f"{name} is not a usable phalanx result: it has no time samples")
    if sizes.get("robot", 0) < 2:
        raise ResultError(
            f"{name} is not a usable phalanx result: it has {sizes.get('robot', 0)} robot(s), "
            "no follower (a result needs the leader and at least one follower)"
        )


def _names(kind: str, names: list[str]) -> str:
    shown = ", ".join(names[:8]) + (f" and {len(names) - 8} more" if len(names) > 8 else "")
    return f"{kind}{'s' if len(names) > 1 else ''} {shown}"
