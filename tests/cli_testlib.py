"""What every CLI test of bad input asserts: one line, ``error: ...``, exit status 2."""

from __future__ import annotations

from typing import Any


def one_error_line(result: Any, *needles: str) -> str:
    """Assert a typer ``CliRunner`` result is a refusal: exit status 2, no traceback, exactly
    one non-blank line starting ``error:``, containing every one of ``needles``; return it."""
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)
    lines = [x for x in result.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    for n in needles:
        assert n in lines[0], result.output
    return lines[0]
