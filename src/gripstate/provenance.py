"""Provenance stored with every artifact: versions of the software that made it."""

from __future__ import annotations

import platform
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["versions", "json_default"]

_PACKAGES = ("gripstate", "numpy", "pandas", "pyarrow", "mujoco", "torch", "optuna", "matplotlib")


def versions(packages: tuple[str, ...] = _PACKAGES) -> dict[str, str]:
    """Installed versions of ``packages`` (``"absent"`` when not installed), Python, platform."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)`` for what artifacts hold besides plain JSON: NumPy, paths."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
