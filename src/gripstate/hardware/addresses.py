"""Device addresses as URLs, parsed strictly: ``tcp://HOST:PORT``, ``rtu:///dev/ttyUSB0``,
``socket://HOST:PORT``.

Strict means: a port is 1..65535 (``:0`` is an error, never "the default"), nothing follows the
port but an optional query, unknown query keys are errors, and a password in the URL never
appears in a message (:func:`redact`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from urllib.parse import SplitResult, parse_qs, urlsplit

__all__ = ["AddressError", "HostPort", "redact", "split_url", "parse_host_port", "query_int"]

_USERINFO = re.compile(r"^(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*://)(?P<user>[^/@:]*)(:[^/@]*)?@")


class AddressError(ValueError):
    """A device address that cannot be used; the message names it (password redacted)."""


def redact(url: str) -> str:
    """``url`` with the password of its user info (if any) replaced by ``***``."""
    return _USERINFO.sub(lambda m: f"{m['scheme']}{m['user']}:***@" if m[3] else m[0], url)


@dataclass(frozen=True)
class HostPort:
    """A parsed ``scheme://HOST:PORT?query`` address."""

    scheme: str
    host: str
    port: int
    query: dict[str, str]


def split_url(url: str, what: str, allowed_query: tuple[str, ...]) -> tuple[SplitResult, dict]:
    """``urlsplit`` plus checks of the query keys; errors name ``what`` and the redacted url."""
    shown = redact(url)
    try:
        parts = urlsplit(url)
    except ValueError as e:  # "Invalid IPv6 URL", a bracketed host that is not an address
        raise AddressError(f"{what} {shown!r}: {e} (an IPv6 host is written [ADDR])") from None
    if parts.fragment:
        raise AddressError(f"{what} {shown!r}: unexpected '#{parts.fragment}'")
    try:
        raw = parse_qs(parts.query, keep_blank_values=True, strict_parsing=bool(parts.query))
    except ValueError:
        raise AddressError(f"{what} {shown!r}: malformed query {parts.query!r}") from None
    unknown = sorted(set(raw) - set(allowed_query))
    if unknown:
        raise AddressError(
            f"{what} {shown!r}: unknown option(s) {unknown}; expected some of {list(allowed_query)}"
        )
    return parts, {k: v[-1] for k, v in raw.items()}


def parse_host_port(
    url: str,
    what: str,
    schemes: tuple[str, ...],
    default_port: int | None,
    allowed_query: tuple[str, ...] = (),
) -> HostPort:
    """Parse ``scheme://HOST[:PORT][?k=v...]`` strictly.

    Raises:
        AddressError: another scheme, no host, a port outside 1..65535 or not a number, a path
            after the port, an unknown query key. The message shows the address redacted.
    """
    shown = redact(url)
    parts, query = split_url(url, what, allowed_query)
    form = f"{schemes[0]}://HOST" + ("[:PORT]" if default_port is not None else ":PORT")
    if parts.scheme not in schemes:
        raise AddressError(f"{what} {shown!r}: expected {form}")
    if parts.path not in ("", "/"):
        raise AddressError(f"{what} {shown!r}: unexpected path {parts.path!r} after the port")
    netloc = parts.netloc.rpartition("@")[2]
    m = re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[^:\[\]]*)(?::(.*))?", netloc)
    host = (m[1] if m else "").strip("[]")
    if not host:
        raise AddressError(f"{what} {shown!r}: expected {form} (no host)")
    port_text = m[2] if m else None
    if port_text is None or port_text == "":
        if default_port is None or port_text == "":
            raise AddressError(f"{what} {shown!r}: expected {form} (no port)")
        port = default_port
    else:
        if not port_text.isdigit():
            raise AddressError(f"{what} {shown!r}: port {port_text!r} is not a number")
        port = int(port_text)
        if not 1 <= port <= 65535:
            raise AddressError(f"{what} {shown!r}: port must be 1..65535, got {port}")
    return HostPort(parts.scheme, host, port, query)


def query_int(query: dict[str, str], key: str, default: int, lo: int, hi: int, where: str) -> int:
    """An integer query option in ``lo..hi``; ``where`` (the redacted address) names it."""
    if key not in query:
        return default
    text = query[key]
    if not text.strip().lstrip("-").isdigit():
        raise AddressError(f"{where}: {key}={text!r} is not an integer")
    value = int(text)
    if not lo <= value <= hi:
        raise AddressError(f"{where}: {key} must be {lo}..{hi}, got {value}")
    return value
