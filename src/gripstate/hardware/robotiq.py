"""Client of the Robotiq 3-Finger gripper over Modbus TCP or Modbus RTU (pymodbus 3.16).

Transports and addresses (Robotiq 3F manual, "Communication"; ``shared/reference/robotiq-3f.md``):

* **Modbus TCP**: port 502, factory address 192.168.1.11; the unit id is ignored in practice
  (drivers send 0, 2 or 9). Command = FC16 write of 8 registers at 0; status = FC04 read of 8
  input registers at 0.
* **Modbus RTU**: RS485, 115200 baud, 8N1, unit id 9. Command = FC16 at 0x03E8; status = FC03
  read of 8 holding registers at 0x07D0.

The register layout is a value of its own (:data:`TCP_LAYOUT`, :data:`RTU_LAYOUT`), separate
from the transport, so the RTU addressing can be tested against the simulated gripper over TCP.

Example::

    with RobotiqGripper.from_url("tcp://192.168.1.11") as gripper:
        gripper.activate()
        gripper.move(200, speed=64, force=100)      # all fingers
        gripper.move(120, finger="A")               # finger A alone (individual control)
        print(gripper.status().summary())

Naming: ``close()`` closes the *connection* (it is what ``with`` calls); the hand itself opens
and closes with :meth:`RobotiqGripper.open_fingers` / :meth:`RobotiqGripper.close_fingers`.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from gripstate.hardware.addresses import (
    AddressError,
    parse_host_port,
    query_int,
    redact,
    split_url,
)
from gripstate.hardware.robotiq_registers import (
    FINGERS,
    N_REGISTERS,
    ActivationStatus,
    FaultSeverity,
    FingerCommand,
    GraspMode,
    GripperCommand,
    GripperStatus,
    MotionStatus,
    ObjectStatus,
    RegisterError,
    decode_positions,
    decode_status,
    encode_command,
)

__all__ = [
    "RegisterLayout",
    "TCP_LAYOUT",
    "RTU_LAYOUT",
    "DEFAULT_TCP_HOST",
    "DEFAULT_TCP_PORT",
    "DEFAULT_RTU_UNIT",
    "DEFAULT_RTU_BAUDRATE",
    "GripperError",
    "GripperConnectionError",
    "io_detail",
    "GripperTimeout",
    "GripperFault",
    "RobotiqGripper",
    "parse_mode",
]

DEFAULT_TCP_HOST = "192.168.1.11"
DEFAULT_TCP_PORT = 502
DEFAULT_TCP_UNIT = 0
DEFAULT_RTU_UNIT = 9
DEFAULT_RTU_BAUDRATE = 115200
DEFAULT_POLL_S = 0.02  # status polling period while waiting (the gripper updates at 100 Hz)


class GripperError(RuntimeError):
    """Communication with the gripper failed, or it refused a request."""


class GripperConnectionError(GripperError):
    """The connection to the gripper failed or was lost (a reconnect may help)."""


def io_detail(e: BaseException) -> str:
    """A short, lower-case description of an I/O exception (OSError or pymodbus's), e.g.
    ``"connection reset by peer"``, without pymodbus's ``[Connection] Client host:port:`` prefix."""
    if isinstance(e, OSError) and e.strerror:
        text = e.strerror
    else:
        text = str(getattr(e, "string", None) or e) or type(e).__name__
        text = re.sub(r"^(Modbus Error: )?\[[^\]]*\]\s*", "", text)
        text = re.sub(r"^Modbus\w*Client [^:]*:\d+:\s*", "", text)
        text = re.sub(r"\s*\[Modbus\w*Client [^\]]*\]", "", text)
    return text[:1].lower() + text[1:]


class GripperTimeout(GripperError):
    """The gripper did not reach the awaited state in time (the message gives its last status)."""


class GripperFault(GripperError):
    """The gripper reports a fault (gFLT) that stops the request."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class RegisterLayout:
    """Where the command and status blocks live for one transport.

    Attributes:
        name: "tcp" or "rtu" (for messages).
        command_address: first register of the FC16 command write.
        status_address: first register of the status read.
        status_input_registers: True = FC04 (input registers), False = FC03 (holding).
    """

    name: str
    command_address: int
    status_address: int
    status_input_registers: bool


TCP_LAYOUT = RegisterLayout("tcp", 0x0000, 0x0000, True)
RTU_LAYOUT = RegisterLayout("rtu", 0x03E8, 0x07D0, False)


def parse_mode(mode: str | int | GraspMode) -> GraspMode:
    """``"basic"|"pinch"|"wide"|"scissor"`` (or 0..3) -> :class:`GraspMode`."""
    if isinstance(mode, GraspMode):
        return mode
    if isinstance(mode, int):
        try:
            return GraspMode(mode)
        except ValueError:
            pass
    else:
        try:
            return GraspMode[str(mode).strip().upper()]
        except KeyError:
            pass
    raise ValueError(
        f"grasp mode {mode!r}: expected one of {[m.name.lower() for m in GraspMode]} or 0..3"
    )


def _held_request(status: GripperStatus, name: str) -> int:
    """The request that keeps finger ``name`` where it is (see :meth:`RobotiqGripper.resume`)."""
    f = status.fingers[name]
    if name != "S" and f.object == ObjectStatus.CONTACT_CLOSING:
        beyond = [e for e in (f.requested, status.fingers["A"].requested) if e > f.position]
        if beyond:
            return min(beyond)
    return f.position


class RobotiqGripper:
    """A Robotiq 3F gripper behind a pymodbus synchronous client.

    Args:
        client: a connected-or-not ``pymodbus.client.ModbusTcpClient`` / ``ModbusSerialClient``.
        layout: :data:`TCP_LAYOUT` or :data:`RTU_LAYOUT`.
        device_id: Modbus unit id (9 on RTU; ignored by the gripper over TCP).
        address: human description of where it is (``tcp://host:port``), for messages.
        clock, sleep: time source and sleep used while waiting (injected in tests).
        poll_s: status polling period while waiting, seconds.
    """

    def __init__(
        self,
        client: Any,
        layout: RegisterLayout = TCP_LAYOUT,
        device_id: int = DEFAULT_TCP_UNIT,
        address: str = "gripper",
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        poll_s: float = DEFAULT_POLL_S,
    ) -> None:
        if not 0 <= device_id <= 247:
            raise ValueError(f"device_id {device_id}: expected a Modbus unit id in 0..247")
        if not poll_s > 0:
            raise ValueError(f"poll_s {poll_s}: expected a positive number of seconds")
        self.client = client
        self.layout = layout
        self.device_id = device_id
        self.address = address
        self._clock = clock
        self._sleep = sleep
        self.poll_s = poll_s
        self._command = GripperCommand(activate=False)

    # ---- construction ---------------------------------------------------------------------
    @classmethod
    def tcp(
        cls,
        host: str = DEFAULT_TCP_HOST,
        port: int = DEFAULT_TCP_PORT,
        device_id: int = DEFAULT_TCP_UNIT,
        timeout_s: float = 1.0,
        layout: RegisterLayout = TCP_LAYOUT,
        **kwargs: Any,
    ) -> RobotiqGripper:
        """Modbus TCP (default: the factory address 192.168.1.11, port 502)."""
        from pymodbus.client import ModbusTcpClient

        client = ModbusTcpClient(host, port=port, timeout=timeout_s, retries=1)
        return cls(client, layout, device_id, f"tcp://{host}:{port}", **kwargs)

    @classmethod
    def rtu(
        cls,
        port: str = "/dev/ttyUSB0",
        device_id: int = DEFAULT_RTU_UNIT,
        baudrate: int = DEFAULT_RTU_BAUDRATE,
        timeout_s: float = 1.0,
        **kwargs: Any,
    ) -> RobotiqGripper:
        """Modbus RTU over RS485 (115200 8N1, unit 9 by default)."""
        from pymodbus.client import ModbusSerialClient

        client = ModbusSerialClient(
            port,
            baudrate=baudrate,
            bytesize=8,
            parity="N",
            stopbits=1,
            timeout=timeout_s,
            retries=1,
        )
        return cls(client, RTU_LAYOUT, device_id, f"rtu://{port}", **kwargs)

    @classmethod
    def from_url(cls, url: str, timeout_s: float = 1.0, **kwargs: Any) -> RobotiqGripper:
        """``tcp://HOST[:PORT][?unit=N&layout=rtu]`` or ``rtu:///dev/ttyUSB0[?unit=9&baud=N]``.

        Parsed strictly (:mod:`gripstate.hardware.addresses`): the port is 1..65535, nothing
        may follow it but the query, unknown options are errors; messages redact passwords.
        """
        shown = redact(url)
        scheme = url.partition("://")[0] if "://" in url else ""
        if scheme == "tcp":
            hp = parse_host_port(
                url, "gripper address", ("tcp",), DEFAULT_TCP_PORT, ("unit", "layout")
            )
            layout = {"tcp": TCP_LAYOUT, "rtu": RTU_LAYOUT}.get(hp.query.get("layout", "tcp"))
            if layout is None:
                raise AddressError(f"gripper address {shown!r}: layout must be 'tcp' or 'rtu'")
            unit = query_int(hp.query, "unit", DEFAULT_TCP_UNIT, 0, 247, f"gripper {shown!r}")
            return cls.tcp(hp.host, hp.port, unit, timeout_s, layout, **kwargs)
        if scheme == "rtu":
            parts, query = split_url(url, "gripper address", ("unit", "baud"))
            device = parts.path if not parts.netloc else f"/{parts.netloc}{parts.path}"
            if not device or device == "/":
                raise AddressError(f"gripper address {shown!r}: expected rtu:///dev/ttyUSB0")
            where = f"gripper {shown!r}"
            unit = query_int(query, "unit", DEFAULT_RTU_UNIT, 1, 247, where)
            baud = query_int(query, "baud", DEFAULT_RTU_BAUDRATE, 1200, 4_000_000, where)
            return cls.rtu(device, unit, baud, timeout_s, **kwargs)
        raise AddressError(
            f"gripper address {shown!r}: expected tcp://HOST[:PORT] (Modbus TCP) or "
            "rtu:///dev/ttyUSB0 (Modbus RTU over RS485)"
        )

    # ---- connection -----------------------------------------------------------------------
    def connect(self) -> RobotiqGripper:
        try:
            ok = self.client.connect()
        except OSError as e:
            raise GripperConnectionError(
                f"gripper {self.address}: connecting: {io_detail(e)}"
            ) from None
        if not ok:
            hint = (
                "check the address, the Ethernet cable and that the gripper is powered"
                if self.layout.name == "tcp"
                else "check the serial device, its permissions (dialout group) and the RS485 wiring"
            )
            raise GripperConnectionError(
                f"gripper {self.address}: connecting: no connection ({hint})"
            )
        return self

    def reconnect(self) -> GripperStatus:
        """Drop the connection, open it again and read the status (what a live loop calls
        after an I/O error). Raises :class:`GripperConnectionError` while it is still lost."""
        try:
            self.client.close()
        except OSError:
            pass
        self.connect()
        return self.status()

    def close(self) -> None:
        """Close the Modbus connection (not the fingers: see :meth:`close_fingers`)."""
        self.client.close()

    def __enter__(self) -> RobotiqGripper:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- raw registers --------------------------------------------------------------------
    def _call(self, operation: str, fn: Callable[[], Any]) -> Any:
        """Run one Modbus request; errors name the gripper and the operation."""
        from pymodbus.exceptions import ModbusException

        try:
            response = fn()
        except (ModbusException, OSError) as e:
            raise GripperConnectionError(
                f"gripper {self.address}: {operation}: {io_detail(e)}"
            ) from None
        if response is None or response.isError():
            code = getattr(response, "exception_code", None)
            detail = f"Modbus exception code {code}" if code is not None else "error reply"
            raise GripperError(f"gripper {self.address}: {operation}: {detail}")
        return response

    def write(self, cmd: GripperCommand) -> None:
        """Send one full command (FC16, 8 registers)."""
        registers = encode_command(cmd)
        address = self.layout.command_address
        self._call(
            f"writing the command registers at 0x{address:04X}",
            lambda: self.client.write_registers(address, registers, device_id=self.device_id),
        )
        self._command = cmd

    def read_registers(self) -> list[int]:
        """The 8 raw status registers."""
        if self.layout.status_input_registers:
            read, kind = self.client.read_input_registers, "input"
        else:
            read, kind = self.client.read_holding_registers, "holding"
        address = self.layout.status_address
        operation = f"reading {kind} registers at 0x{address:04X}"
        response = self._call(
            operation, lambda: read(address, count=N_REGISTERS, device_id=self.device_id)
        )
        regs = list(response.registers)
        if len(regs) != N_REGISTERS:
            raise GripperError(
                f"gripper {self.address}: {operation}: {len(regs)} registers returned, "
                f"expected {N_REGISTERS}"
            )
        return regs

    def positions_and_mode(
        self, names: tuple[str, ...] = ("A", "B", "C")
    ) -> tuple[list[int], GraspMode]:
        """One status read, decoded only as far as the live loop needs: the named fingers'
        encoder positions (gPO, 0..255) and the grasping mode (see
        :func:`~gripstate.hardware.robotiq_registers.decode_positions`)."""
        try:
            return decode_positions(self.read_registers(), names)
        except RegisterError as e:
            raise GripperError(f"gripper at {self.address}: malformed status ({e})") from None

    def status(self) -> GripperStatus:
        """Read and decode the status block."""
        try:
            return decode_status(self.read_registers())
        except RegisterError as e:
            raise GripperError(f"gripper at {self.address}: malformed status ({e})") from None

    @property
    def last_command(self) -> GripperCommand:
        return self._command

    # ---- waiting --------------------------------------------------------------------------
    def wait_for(
        self, done: Callable[[GripperStatus], bool], timeout_s: float, what: str
    ) -> GripperStatus:
        """Poll the status until ``done(status)``; raise on a major fault or after ``timeout_s``."""
        deadline = self._clock() + timeout_s
        while True:
            status = self.status()
            if status.fault and status.fault_severity == FaultSeverity.MAJOR:
                raise GripperFault(
                    f"gripper at {self.address}: {what} stopped by fault "
                    f"{status.fault_message}; reset with `gripstate gripper activate`",
                    status.fault,
                )
            if done(status):
                return status
            if self._clock() >= deadline:
                raise GripperTimeout(
                    f"gripper at {self.address}: {what} did not finish within {timeout_s} s; "
                    f"last status: {status.summary()}"
                )
            self._sleep(self.poll_s)

    # ---- high level -----------------------------------------------------------------------
    def activate(
        self, timeout_s: float = 20.0, mode: str | GraspMode = GraspMode.BASIC
    ) -> GripperStatus:
        """Reset, then activate and wait until gIMC = 3 (activation complete).

        The fingers move during activation (they open and calibrate): keep the hand clear.
        A reset (rACT = 0) first also clears major faults such as 0x0F.
        """
        mode = parse_mode(mode)
        self.write(GripperCommand(activate=False, mode=mode))
        self.write(GripperCommand(activate=True, mode=mode))
        status = self.wait_for(
            lambda s: s.activated and s.activation == ActivationStatus.DONE,
            timeout_s,
            "activation",
        )
        # Requests start where the fingers are, so a later single-finger move keeps the others.
        fingers = {n: FingerCommand(status.fingers[n].position, 255, 0) for n in FINGERS}
        self._command = replace(self._command, fingers=fingers)
        return status

    def resume(self) -> GripperStatus:
        """Carry on with a gripper activated earlier (by another process or program).

        Reads the status and takes its mode as this client's command state, so :meth:`move`
        can be used without a new activation. The status cannot tell which fingers a later
        single-finger move must keep where: it does not carry rICF, and the echoes gPRB/gPRC
        repeat the rPRB/rPRC bytes as written even while rICF = 0 makes B and C follow rPRA
        (Robotiq 3F manual, section 4.5 and the Modbus example, step 5: gPRB = gPRC = 0x00 after
        only rPRA was written). So every finger's request is taken as its *current position*
        (gPO): a ``move(..., finger="A")`` after ``resume()`` holds B and C where they are and
        can never open or close them towards a stale register. A finger stopped by contact
        while closing (gDT = 2) keeps squeezing instead: its request is the smallest echo (its
        own or A's) beyond its position, a closing request whichever rICF was. Speed and force
        are not echoed by the gripper: later single-finger moves send speed 255 and force 0 for
        the fingers they do not move.
        """
        status = self.status()
        if not status.ready:
            raise GripperError(
                f"gripper at {self.address} is not activated ({status.summary()}); run "
                "`gripstate gripper activate` (or RobotiqGripper.activate()) first"
            )
        fingers = {n: FingerCommand(_held_request(status, n), 255, 0) for n in FINGERS}
        self._command = GripperCommand(
            activate=True,
            mode=status.mode,
            go=status.go,
            individual_fingers=True,  # each finger's own request (its position) until a move
            fingers=fingers,
        )
        return status

    def _require_active(self, what: str) -> None:
        if not self._command.activate:
            raise GripperError(
                f"gripper at {self.address}: {what} before activation; call activate() first "
                "(or `gripstate gripper activate`)"
            )

    def set_mode(self, mode: str | GraspMode, timeout_s: float = 10.0) -> GripperStatus:
        """Change the grasping mode (basic, pinch, wide, scissor) and wait for it."""
        self._require_active("mode change")
        mode = parse_mode(mode)
        self.write(replace(self._command, mode=mode, go=False))
        return self.wait_for(
            lambda s: s.mode == mode and s.activation == ActivationStatus.DONE,
            timeout_s,
            f"mode change to {mode.name.lower()}",
        )

    def move(
        self,
        position: int,
        speed: int = 255,
        force: int = 0,
        finger: str | None = None,
        wait: bool = False,
        timeout_s: float = 10.0,
    ) -> GripperStatus | None:
        """Request a position (0 open .. 255 closed) of all fingers or of one.

        Args:
            position, speed, force: 0..255 each.
            finger: None = all fingers together (rICF = 0); ``"A"``, ``"B"``, ``"C"`` = that
                finger alone (individual control, the other fingers keep their last request);
                ``"S"`` = the scissor axis (rICS = 1).
            wait: poll until the moved finger(s) stop (at the request or on an object).
            timeout_s: limit for ``wait``.
        Returns:
            the final status when ``wait``, else None.
        """
        self._require_active("move")
        request = FingerCommand(position, speed, force)
        fingers = dict(self._command.fingers)
        cmd = self._command
        if finger is None:
            fingers.update({n: request for n in ("A", "B", "C")})
            cmd = replace(cmd, individual_fingers=False)
            moved = ("A", "B", "C")
        elif finger in ("A", "B", "C"):
            if not cmd.individual_fingers:  # B and C followed A so far: keep their request
                fingers.update({n: fingers["A"] for n in ("B", "C")})
            fingers[finger] = request
            cmd = replace(cmd, individual_fingers=True)
            moved = (finger,)
        elif finger == "S":
            fingers["S"] = request
            cmd = replace(cmd, individual_scissor=True)
            moved = ("S",)
        else:
            raise ValueError(f"finger {finger!r}: expected None (all), 'A', 'B', 'C' or 'S'")
        self.write(replace(cmd, go=True, fingers=fingers))
        if not wait:
            return None
        # The status may still show the previous request for a cycle: wait for its echo (gPRA
        # echoes the common request when all fingers move together).
        echo = moved[0]
        return self.wait_for(
            lambda s: (
                s.fingers[echo].requested == position
                and all(s.fingers[n].object != ObjectStatus.MOVING for n in moved)
            ),
            timeout_s,
            f"move of {'all fingers' if finger is None else 'finger ' + finger} to {position}",
        )

    def open_fingers(self, speed: int = 255, force: int = 0, **kwargs: Any) -> GripperStatus | None:
        """Open all fingers (position 0)."""
        return self.move(0, speed, force, **kwargs)

    def close_fingers(
        self, speed: int = 255, force: int = 0, **kwargs: Any
    ) -> GripperStatus | None:
        """Close all fingers (position 255; they stop on an object)."""
        return self.move(255, speed, force, **kwargs)

    def stop(self) -> None:
        """Stop the fingers where they are (rGTO = 0)."""
        self._require_active("stop")
        self.write(replace(self._command, go=False))

    def positions(self, names: tuple[str, ...] = ("A", "B", "C")) -> list[int]:
        """Encoder positions of the named fingers (one status read)."""
        return self.status().positions(names)

    def moving(self) -> bool:
        return self.status().motion == MotionStatus.MOVING
