"""Where the package's data files are, in a source checkout or once installed.

``config/`` ships as ``share/bipgait_ros/config`` of the install prefix (ament index
layout); in a source checkout it is the repository's ``config/``. No other dependency,
so every layer may use it.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "bipgait_ros"
ROBOT_FILE_NAME = "bip.yaml"


def _source_tree() -> Path | None:
    """The repository this module runs from, if it runs from a source checkout."""
    root = Path(__file__).resolve().parents[1]
    manifest = root / "package.xml"
    if manifest.is_file() and f"<name>{PACKAGE}</name>" in manifest.read_text():
        return root
    return None


def packaged_config_candidates(name: str) -> list[Path]:
    """Where a file of ``config/`` may be: source tree, this prefix's share, ament prefixes."""
    out = []
    src = _source_tree()
    if src is not None:
        out.append(src / "config" / name)
    out.append(Path(sys.prefix) / "share" / PACKAGE / "config" / name)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(Path(prefix) / "share" / PACKAGE / "config" / name)
    return out


def packaged_config_file(name: str) -> Path:
    """The first existing ``config/<name>`` of this package; raises FileNotFoundError."""
    candidates = packaged_config_candidates(name)
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"config/{name} of {PACKAGE} not found; looked in: "
        + ", ".join(str(p) for p in candidates)
        + " (install the package with scripts/setup.sh, or give the path explicitly)")


def packaged_robot_file() -> Path:
    """The robot file shipped with the package (``config/bip.yaml``)."""
    return packaged_config_file(ROBOT_FILE_NAME)


