"""The example plug-in (examples/plugin-controller) made visible to a child process the way
an installed package is: its source on the path and a `.dist-info` folder holding its entry
point, which importlib.metadata (and so phalanx's registry) finds. No pip, no network."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "plugin-controller"


def install_metadata(site: Path) -> Path:
    """Write phalanx_pd's dist-info (METADATA, entry_points.txt) into `site`."""
    project = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]
    info = site / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n"
    )
    lines = []
    for group, entries in project["entry-points"].items():
        lines.append(f"[{group}]")
        lines += [f"{name} = {value}" for name, value in entries.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return info


def plugin_env(tmp: Path) -> dict[str, str]:
    """An environment whose Python finds phalanx_pd and its entry point."""
    site = tmp / "site"
    install_metadata(site)
    paths = [str(EXAMPLE / "src"), str(site), os.environ.get("PYTHONPATH", "")]
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}  # a fresh process's
    return {**env, "PYTHONPATH": os.pathsep.join(p for p in paths if p)}
