"""Provenance stored with every artifact: versions of the software that made it."""

from __future__ import annotations

import platform
import sys
from importlib import metadata

__all__ = ["versions"]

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
