"""Secrets out of messages: passwords in URLs (``postgresql://user:pw@host/db``) and secret
query parameters (``?password=...``) become ``***``.

Every message that may quote a URL given by the user (storage URLs, gripper and taxel
addresses, errors of the libraries behind them) goes through :func:`redact` before it is shown
or stored. A neutral module: the library and the CLI both use it.
"""

from __future__ import annotations

import re

__all__ = ["redact", "MASK"]

MASK = "***"

# scheme://user:password@  (the password may be empty; user names keep their place), also
# after a third slash, as a serial address is shown (rtu:///user:password@/dev/ttyUSB0)
_USERINFO = re.compile(r"(?P<head>[A-Za-z][A-Za-z0-9+.\-]*:///?[^:/@\s]*):(?P<secret>[^@\s]*)@")
# ?password=...  &token=...  (also "password=..." in libpq keyword strings)
_PARAM = re.compile(
    r"(?P<head>\b[A-Za-z_]*(?:password|passwd|pwd|token|secret|api_key|apikey)\s*=\s*)"
    r"(?P<secret>[^&\s;,'\"]+)",
    re.IGNORECASE,
)


def redact(text: object) -> str:
    """``str(text)`` with every URL password and secret parameter replaced by ``***``."""
    out = _USERINFO.sub(lambda m: f"{m['head']}:{MASK}@", str(text))
    return _PARAM.sub(lambda m: f"{m['head']}{MASK}", out)
