"""The contact-sensor (taxel) board over a serial port: gripstate's line protocol and reader.

Hardware (seed paper, section III-B): one velostat taxel per phalanx, nine in all, each in a
voltage divider with a 10 kOhm resistor, read by the 10-bit ADC of a microcontroller at 50 Hz.
Wired with the taxel on the supply side and the 10 kOhm to ground, the divider's output rises
as pressure lowers the velostat's resistance, so **the ADC count rises with pressure**.

Protocol (gripstate's own firmware protocol, version 1; not a standard): the board sends one
ASCII line per sample, 50 lines per second, at 115200 baud 8N1::

    <a1>,<a2>,<a3>,<b1>,<b2>,<b3>,<c1>,<c2>,<c3>\\n

nine decimal ADC counts 0..1023 in the hand's sensor order (finger A proximal, medial, distal,
then B, then C: ``Hand.c_columns`` order), separated by commas (spaces around them are
tolerated), ended by ``\\n`` (``\\r\\n`` is accepted). Lines starting with ``#`` are comments
(e.g. a boot banner ``# gripstate-taxels v1``) and are skipped. Anything else is a malformed
line: :func:`parse_line` raises :class:`TaxelError` naming the port, the line number and what
was expected. docs/hardware.md gives the Arduino side.

Normalisation (seed paper: "zeroed at the beginning of each grasp and normalised between 0 and
1"; the paper does not give the divisor): :mod:`gripstate.sensing`, the same conditioning the
simulator uses, per sensor

    c = clip((raw - raw0) / max(adc_max - raw0, 1), 0, 1)

with ``raw0`` the reading at the start of the grasp (mean of the last ``zero_samples``
samples) and ``adc_max`` = 1023, so an unloaded taxel reads 0 and a taxel at the ADC rail
reads 1 whatever its unloaded level. Readings below the zero clip to 0.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gripstate.hand import ROBOTIQ_3F, Hand
from gripstate.hardware.addresses import parse_host_port, redact
from gripstate.sensing import ZERO_SAMPLES, TaxelConditioner, condition

__all__ = [
    "PROTOCOL_VERSION",
    "TaxelError",
    "TaxelConnectionError",
    "SocketPort",
    "TaxelConfig",
    "TaxelBoard",
    "parse_line",
    "normalise",
    "format_line",
]

PROTOCOL_VERSION = 1
ADC_BITS = 10
ADC_MAX = (1 << ADC_BITS) - 1  # 1023
DEFAULT_BAUDRATE = 115200
MAX_LINE_BYTES = 256  # a valid line is at most ~50 bytes; longer means a wrong baud rate / device


class TaxelError(ValueError):
    """The taxel board sent something that is not a protocol line, or nothing at all."""


class TaxelConnectionError(TaxelError):
    """The taxel board cannot be opened, its port failed, or it went silent (a reconnect may
    help). Messages read ``taxels DEVICE: OPERATION: what happened``."""


def _io_detail(e: BaseException) -> str:
    text = (e.strerror if isinstance(e, OSError) and e.strerror else str(e)) or type(e).__name__
    return text[:1].lower() + text[1:]


class SocketPort:
    """A TCP connection to a taxel board behind a network bridge (``socket://HOST:PORT``).

    pyserial's ``socket://`` port reports at most 1 byte ``in_waiting``, so a line reader on it
    gets one byte per call; this port reads whatever has arrived (up to 64 KiB) with a timeout.
    """

    def __init__(self, url: str, timeout_s: float) -> None:
        hp = parse_host_port(url, "taxel board address", ("socket",), None)
        self.url = redact(url)
        self.timeout_s = timeout_s
        self.sock = socket.create_connection((hp.host, hp.port), timeout=timeout_s)
        self.sock.setblocking(False)

    def read_available(self, timeout_s: float) -> bytes:
        """The bytes that arrived, waiting up to ``timeout_s`` for the first; b"" if none.

        Raises:
            ConnectionError: the board closed the connection.
        """
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        if not ready:
            return b""
        data = self.sock.recv(65536)
        if not data:
            raise ConnectionResetError(0, "connection closed by the board")
        return data

    def write(self, data: bytes) -> int:
        self.sock.sendall(data)
        return len(data)

    def reset_input_buffer(self) -> None:
        while True:
            ready, _, _ = select.select([self.sock], [], [], 0)
            if not ready or not self.sock.recv(65536):
                return

    def close(self) -> None:
        self.sock.close()


def _read_available(port: Any, timeout_s: float, block: bool) -> bytes:
    """What has arrived on ``port`` (a :class:`SocketPort` or a pyserial port), waiting for the
    first byte (up to ``timeout_s``, or the pyserial port's own timeout) when ``block``."""
    if hasattr(port, "read_available"):
        return port.read_available(timeout_s if block else 0.0)
    waiting = getattr(port, "in_waiting", 0)
    if waiting:
        return port.read(waiting)
    if not block:
        return b""
    data = port.read(1)  # waits up to the port's timeout
    waiting = getattr(port, "in_waiting", 0)
    if waiting:
        data += port.read(waiting)
    return data


def parse_line(
    line: str | bytes, n_values: int, adc_max: int = ADC_MAX, source: str = "taxels"
) -> np.ndarray | None:
    """One protocol line -> ``(n_values,)`` int ADC counts; None for a comment or blank line.

    Raises:
        TaxelError: naming ``source`` (port and line number) and what was expected.
    """
    if isinstance(line, bytes):
        try:
            line = line.decode("ascii")
        except UnicodeDecodeError:
            raise TaxelError(
                f"{source}: not ASCII ({line[:40]!r}); is the baud rate {DEFAULT_BAUDRATE}?"
            ) from None
    text = line.strip()
    if not text or text.startswith("#"):
        return None
    parts = text.split(",")
    expected = f"expected {n_values} comma-separated integers 0..{adc_max}"
    if len(parts) != n_values:
        raise TaxelError(f"{source}: {expected}, got {len(parts)} fields in {text[:80]!r}")
    try:
        ints = [int(p, 10) for p in parts]  # int() ignores the spaces around a field
    except ValueError:
        raise TaxelError(f"{source}: {expected}, got {text[:80]!r}") from None
    if min(ints) < 0 or max(ints) > adc_max:
        i = next(i for i, v in enumerate(ints) if not 0 <= v <= adc_max)
        raise TaxelError(f"{source}: {expected}; field {i + 1} is {ints[i]} in {text[:80]!r}")
    return np.array(ints, dtype=np.int64)


def format_line(counts: np.ndarray | list[int]) -> bytes:
    """The protocol line for ``counts`` (what the firmware sends; used by tests and demos)."""
    return (",".join(str(int(v)) for v in np.ravel(counts)) + "\n").encode("ascii")


def normalise(raw: np.ndarray, zero: np.ndarray, adc_max: int = ADC_MAX) -> np.ndarray:
    """Zeroed, normalised readings in [0, 1] (see the module docstring).

    Args:
        raw: ADC counts, any shape.
        zero: counts at the start of the grasp, same shape (or broadcastable).
        adc_max: full-scale ADC count (1023 for 10 bits).
    """
    return condition(raw, zero, adc_max)  # gripstate.sensing: the simulator's rule too


@dataclass
class TaxelConfig:
    """Reader settings.

    Attributes:
        adc_max: full-scale count (1023 = 10-bit ADC).
        zero_samples: how many recent samples are averaged into the zero (raw0).
        timeout_s: longest wait for a line before :class:`TaxelError` (the board sends 50/s).
        max_bad_lines: malformed lines in a row tolerated (skipped, counted) before raising;
            0 = raise on the first one. The first line after opening is dropped (it is
            usually cut in half).
    """

    adc_max: int = ADC_MAX
    zero_samples: int = ZERO_SAMPLES
    timeout_s: float = 0.5
    max_bad_lines: int = 3

    def __post_init__(self) -> None:
        if not 1 <= self.adc_max <= 65535:
            raise ValueError(f"adc_max {self.adc_max}: expected 1..65535")
        if self.zero_samples < 1:
            raise ValueError(f"zero_samples {self.zero_samples}: expected at least 1")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s {self.timeout_s}: expected a positive number")
        if self.max_bad_lines < 0:
            raise ValueError(f"max_bad_lines {self.max_bad_lines}: expected 0 or more")


class TaxelBoard:
    """Reads the taxel board's lines from a pyserial port; a live ``ContactSource``.

    Args:
        port: an open pyserial port (``serial.Serial`` or ``serial_for_url(...)``) with a
            read timeout set.
        hand: gives the sensor count and order (``hand.n_fingers * hand.n_sensors`` values).
        config: see :class:`TaxelConfig`.
        name: for messages (the device path).
        skip_first_line: drop the first line received (cut in half when the port opens
            mid-line). Tests writing whole lines to ``loop://`` pass False.
        clock: monotonic seconds, to notice a board that stopped sending.
    """

    def __init__(
        self,
        port: Any,
        hand: Hand = ROBOTIQ_3F,
        config: TaxelConfig | None = None,
        name: str = "taxels",
        skip_first_line: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.port = port
        self._clock = clock
        self._last_sample_at = clock()
        self.hand = hand
        self.config = config or TaxelConfig()
        self.name = name
        self.shape = (hand.n_fingers, hand.n_sensors)
        self.n_values = hand.n_fingers * hand.n_sensors
        self.lines_read = 0
        self.bad_lines = 0
        self._bad_in_a_row = 0
        self._buffer = bytearray()
        self._skip_first = skip_first_line
        self._conditioner = TaxelConditioner(
            self.shape, self.config.adc_max, self.config.zero_samples
        )
        self._latest: np.ndarray | None = None
        self.url: str | None = None  # set by open(): what reconnect() reopens
        self.baudrate = DEFAULT_BAUDRATE

    @classmethod
    def open(
        cls,
        url: str,
        hand: Hand = ROBOTIQ_3F,
        config: TaxelConfig | None = None,
        baudrate: int = DEFAULT_BAUDRATE,
    ) -> TaxelBoard:
        """Open a serial device (``/dev/ttyACM0``, ``COM3``), ``socket://HOST:PORT`` (a board
        behind a network bridge, read by :class:`SocketPort`) or another pyserial URL
        (``loop://``). The board keeps the address, so :meth:`reconnect` can reopen it."""
        config = config or TaxelConfig()
        board = cls(_open_port(url, config, baudrate), hand, config, name=redact(url))
        board.url, board.baudrate = url, baudrate
        return board

    def reconnect(self) -> np.ndarray:
        """Close and reopen the port (only for boards made by :meth:`open`), then wait for a
        whole line; the grasp's zero is kept. Returns the new sample, ``(F, S)`` counts.

        Raises:
            TaxelConnectionError: the board cannot be opened or sends nothing.
        """
        if self.url is None:
            raise TaxelConnectionError(f"taxels {self.name}: reconnecting: not opened by URL")
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - a broken port may fail to close; it is replaced
            pass
        self.port = _open_port(self.url, self.config, self.baudrate)
        self._buffer.clear()
        self._skip_first = True
        self._latest = None
        self._bad_in_a_row = 0
        return self.latest_raw()

    def close(self) -> None:
        self.port.close()

    def __enter__(self) -> TaxelBoard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- reading --------------------------------------------------------------------------
    def _take_lines(self) -> list[bytes]:
        lines = []
        while (i := self._buffer.find(b"\n")) >= 0:
            lines.append(bytes(self._buffer[: i + 1]))
            del self._buffer[: i + 1]
        if len(self._buffer) > MAX_LINE_BYTES:
            head = bytes(self._buffer[:40])
            self._buffer.clear()
            raise TaxelError(
                f"taxels {self.name}: more than {MAX_LINE_BYTES} bytes without a newline "
                f"({head!r}); is this the taxel board, at {DEFAULT_BAUDRATE} baud?"
            )
        return lines

    def _fill(self, block: bool) -> int:
        """Move the bytes that arrived into the buffer; returns how many."""
        import serial

        try:
            data = _read_available(self.port, self.config.timeout_s, block)
        except (OSError, serial.SerialException) as e:
            raise TaxelConnectionError(f"taxels {self.name}: reading: {_io_detail(e)}") from None
        self._buffer += data
        return len(data)

    def _accept(self, line: bytes) -> np.ndarray | None:
        if self._skip_first:
            self._skip_first = False
            return None
        self.lines_read += 1
        source = f"taxels {self.name}, line {self.lines_read}"
        try:
            values = parse_line(line, self.n_values, self.config.adc_max, source)
        except TaxelError:
            self.bad_lines += 1
            self._bad_in_a_row += 1
            if self._bad_in_a_row > self.config.max_bad_lines:
                raise
            return None
        if values is None:
            return None
        self._bad_in_a_row = 0
        return values.reshape(self.shape)

    def poll(self, block: bool = True) -> int:
        """Read whatever has arrived (waiting up to the timeout for something when ``block``);
        returns how many samples were parsed. The newest becomes :meth:`latest_raw`."""
        deadline = self._clock() + self.config.timeout_s
        n = 0
        while True:
            got = self._fill(block and n == 0)
            for line in self._take_lines():
                values = self._accept(line)
                if values is not None:
                    self._latest = values
                    self._conditioner.observe(values)
                    n += 1
            if n or not block or got == 0 or self._clock() >= deadline:
                break  # got == 0: the port's own timeout passed with nothing
        if n:
            self._last_sample_at = self._clock()
        return n

    def latest_raw(self) -> np.ndarray:
        """The newest sample, ``(F, S)`` ADC counts, reading new lines first.

        Raises:
            TaxelError: when no sample arrived within the timeout.
        """
        new = self.poll(block=self._latest is None)
        if self._latest is None:
            raise TaxelConnectionError(
                f"taxels {self.name}: reading: no sample from the taxel board within "
                f"{self.config.timeout_s} s "
                "(is it plugged in and running gripstate's firmware at "
                f"{DEFAULT_BAUDRATE} baud?)"
            )
        if not new and self._clock() - self._last_sample_at > self.config.timeout_s:
            raise TaxelConnectionError(
                f"taxels {self.name}: reading: the taxel board stopped sending (no line for "
                f"more than {self.config.timeout_s} s)"
            )
        return self._latest

    # ---- ContactSource --------------------------------------------------------------------
    def zero(self) -> None:
        """Take the current reading (mean of the recent ``zero_samples``) as the grasp's zero."""
        self.latest_raw()
        self._conditioner.zero()

    @property
    def zero_counts(self) -> np.ndarray:
        return self._conditioner.zero_counts

    def read(self) -> np.ndarray:
        """Newest sample, zeroed and normalised: ``(F, S)`` in [0, 1]."""
        return self._conditioner.condition(self.latest_raw())


def _open_port(url: str, config: TaxelConfig, baudrate: int) -> Any:
    """A :class:`SocketPort` for ``socket://``, else a pyserial port; input buffer emptied."""
    import serial

    shown = redact(url)
    try:
        if url.startswith("socket://"):
            port: Any = SocketPort(url, config.timeout_s)
        else:
            port = serial.serial_for_url(url, baudrate=baudrate, timeout=config.timeout_s)
    except (serial.SerialException, OSError) as e:
        raise TaxelConnectionError(
            f"taxels {shown}: opening: {_io_detail(e)} (cannot open the taxel board at "
            f"{shown!r}: check the cable, the device name and permissions, e.g. membership of "
            "the dialout group)"
        ) from None
    except ValueError as e:  # a malformed address (already named) or a pyserial setting
        raise TaxelError(str(e) if shown in str(e) else f"taxels {shown}: {e}") from None
    try:
        port.reset_input_buffer()
    except (serial.SerialException, OSError, AttributeError):
        pass
    return port
