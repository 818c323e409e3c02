"""Import a script of the repository (docs/ or benchmarks/) from its file, for tests.

The scripts run as ``python benchmarks/NAME.py``, not as a package, so tests load them by
path. A benchmark script imports its neighbours (``_meta``, ``_corpus``) by bare name, so
``benchmarks/`` goes on ``sys.path``, last, where it shadows nothing.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load_script(relative: str) -> ModuleType:
    """The module of ``ROOT / relative`` (e.g. ``"benchmarks/fewshot.py"``), freshly executed."""
    path = ROOT / relative
    if path.parent.name == "benchmarks" and str(path.parent) not in sys.path:
        sys.path.append(str(path.parent))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
