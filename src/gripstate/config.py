"""Helpers for the typed dataclass configs saved beside every artifact."""

from __future__ import annotations

import numbers
import re
from dataclasses import fields
from typing import Any, TypeVar

import numpy as np

__all__ = ["config_from_dict"]

T = TypeVar("T")


def config_from_dict(cls: type[T], d: Any, source: str) -> T:
    """Build the dataclass ``cls`` from a JSON object, naming ``source`` in every error.

    Unknown fields are an error (a typo must not be silently ignored); type and value errors
    of the dataclass's own validation are re-raised as ``ValueError`` with ``source``.
    """
    if not isinstance(d, dict):
        raise ValueError(f"{source}: expected a JSON object")
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{source}: unknown fields {unknown}; expected some of {sorted(known)}")
    dotted = re.fullmatch(r"[A-Za-z_][\w.]*", source) is not None  # "ExperimentConfig.physics"
    for f in fields(cls):  # type: ignore[arg-type]
        if f.name in d:
            where = f"{source}.{f.name}" if dotted else f"{source}: {f.name}"
            _check_scalar(d[f.name], f.type, where)
    try:
        return cls(**d)
    except (TypeError, ValueError) as e:
        text = str(e)
        raise ValueError(text if text.startswith(source) else f"{source}: {text}") from None


# the annotation (a string, under ``from __future__ import annotations``) -> what a JSON value
# of it may be; other annotations (nested configs, tuples) are checked by their own classes
_SCALARS: dict[str, tuple[str, Any]] = {
    "bool": ("true or false", lambda v: _is_bool(v)),
    "int": ("an integer", lambda v: isinstance(v, numbers.Integral) and not _is_bool(v)),
    "float": ("a number", lambda v: isinstance(v, numbers.Real) and not _is_bool(v)),
    "str": ("a string", lambda v: isinstance(v, str)),
}


def _is_bool(v: Any) -> bool:
    return isinstance(v, (bool, np.bool_))


def _check_scalar(value: Any, annotation: Any, where: str) -> None:
    """Raise ``ValueError`` when ``value`` is not of the field's plain type (``"no"`` for a
    bool, ``true`` for an integer): JSON's truthy strings must not pass as settings."""
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    parts = [p.strip() for p in text.split("|")]
    optional = "None" in parts
    kinds = [p for p in parts if p != "None"]
    if len(kinds) != 1 or kinds[0] not in _SCALARS or (optional and value is None):
        return
    expected, ok = _SCALARS[kinds[0]]
    if not ok(value):
        raise ValueError(
            f"{where}: expected {expected}{' or null' if optional else ''}, got {value!r}"
        )
