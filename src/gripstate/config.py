"""Helpers for the typed dataclass configs saved beside every artifact."""

from __future__ import annotations

from dataclasses import fields
from typing import Any, TypeVar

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
    try:
        return cls(**d)
    except (TypeError, ValueError) as e:
        text = str(e)
        raise ValueError(text if text.startswith(source) else f"{source}: {text}") from None
