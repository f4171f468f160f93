"""Size and write time of result.nc for the 80 s paper run: uncompressed, lossless compressed
and the default (bit-rounded to the solver tolerance, io/_quantize.py). Run on demand:

    python benchmarks/bench_result_file.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import phalanx as px


def main() -> None:
    ds = px.simulate(px.load_scenario("paper-sine"))
    raw = sum(v.nbytes for v in ds.data_vars.values()) + ds.time.nbytes
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        start = time.perf_counter()
        plain = Path(tmp) / "plain.nc"
        ds.to_netcdf(plain, engine="h5netcdf")  # what save wrote before compression
        rows.append(("uncompressed (xarray default)", plain, time.perf_counter() - start))
        for label, bits in (("lossless, zlib", 52), ("default: 27 bits, zlib", None)):
            start = time.perf_counter()
            path = px.save(ds, Path(tmp) / f"{bits}.nc", significant_bits=bits)
            rows.append((label, path, time.perf_counter() - start))
        print(f"80 s paper-sine, {ds.sizes['time']} samples, data {raw / 1e6:.1f} MB")
        base = plain.stat().st_size
        for label, path, seconds in rows:
            size = path.stat().st_size
            print(f"{label:32s} {size / 1e6:6.2f} MB  {size / base:5.1%}  write {seconds:.2f} s")


if __name__ == "__main__":
    main()
