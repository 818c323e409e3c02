"""A simulated Robotiq 3F behind a real Modbus TCP server, for tests, demos and the live loop.

:class:`SimulatedGripper` is the device model (no I/O): it accepts the same 16 command bytes as
the real gripper and answers the same 16 status bytes (see
:mod:`gripstate.hardware.robotiq_registers`). Its time comes from an injected clock, so a test
can step it deterministically. :class:`SimulatedGripperServer` puts it behind a pymodbus
``ModbusTcpServer`` (in a background thread) with the register layout of both transports:

* TCP layout: command = holding registers 0..7 (FC16), status = input registers 0..7 (FC04);
* RTU layout: command = holding registers 0x03E8..0x03EF, status = holding 0x07D0..0x07D7
  (FC03), so the RTU addressing of :class:`~gripstate.hardware.robotiq.RobotiqGripper` can be
  exercised over TCP.

What the model does (and does not) reproduce. Manual references are to the Robotiq 3-Finger
Adaptive Robot Gripper instruction manual (2008-2014 edition), section 4.5 "Robot input
registers & status" and its Modbus TCP / RTU examples:

* activation (rising edge of rACT): gIMC 1 while the fingers open, then 3; it lasts at least
  ``activation_time_s`` and until every finger is fully open, so reactivating a closed hand
  never reports done half-way; rACT = 0 resets (and clears faults); a mode change shows gIMC 2
  for ``mode_change_time_s``;
* gGTO reads 0 while an activation, a mode change or an automatic release runs, and gSTA / gDT
  are 0 whenever gGTO = 0 (section 4.5: "only meaningful if gGTO = 1"), so a freshly
  activated gripper answers 0x31 / 0x00, as in the manual's example (step 2);
* the echoes gPRA/gPRB/gPRC/gPRS repeat the rPR bytes as written; with rICF = 0 fingers B and C
  follow rPRA but their echoes stay at rPRB / rPRC (the manual's example, step 5: gPRB =
  gPRC = 0x00 after only rPRA was written);
* automatic release (rATR): gIMC 0 ("in reset (or automatic release) state", section 4.5) with
  gACT still echoing rACT, fault 0x0B while the fingers open, then 0x0F;
* with rGTO = 1 each finger moves toward its requested position at a rate that grows linearly
  with rSP (``min_rate`` .. ``max_rate`` counts/s); a finger that meets its obstacle while
  closing stops there (gDT = 2, "stopped by contact while closing"), otherwise it stops at the
  request (gDT = 3); gSTA summarises fingers A, B, C;
* priority faults 0x05 (action during activation), 0x06 (action during mode change) and 0x07
  (action before activation); after an automatic release only a reset (rACT = 0) helps;
* current: a small value while moving and one proportional to rFR while blocked by an object
  (the real gCU is uncalibrated too);
* not modelled: the scissor geometry of each mode (the scissor moves only under rICS), finger
  dynamics, the real rates (the defaults are for demos, not measured), opening contacts.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from gripstate.hardware.robotiq_registers import (
    FINGERS,
    N_REGISTERS,
    STATUS_FIELDS,
    ActivationStatus,
    GraspMode,
    GripperCommand,
    GripperStatus,
    MotionStatus,
    ObjectStatus,
    bytes_to_registers,
    decode_command,
    decode_status,
    pack_fields,
)

__all__ = [
    "SimulatedGripperConfig",
    "SimulatedGripper",
    "SimulatedGripperServer",
    "TCP_COMMAND_ADDRESS",
    "TCP_STATUS_ADDRESS",
    "RTU_COMMAND_ADDRESS",
    "RTU_STATUS_ADDRESS",
    "parse_obstacles",
]

TCP_COMMAND_ADDRESS = 0
TCP_STATUS_ADDRESS = 0
RTU_COMMAND_ADDRESS = 0x03E8
RTU_STATUS_ADDRESS = 0x07D0
_FC_READ_HOLDING, _FC_READ_INPUT = 3, 4
_FC_WRITE_SINGLE, _FC_WRITE_MULTIPLE = 6, 16
_MOVING_CURRENT = 8  # gCU while a finger moves freely (uncalibrated counts)
_AT_POSITION_TOL = 0.5  # counts: closer than this to the request counts as arrived


@dataclass
class SimulatedGripperConfig:
    """Parameters of the simulated gripper.

    Attributes:
        activation_time_s: how long gIMC stays at 1 after rACT rises.
        mode_change_time_s: how long gIMC stays at 2 after rMOD changes.
        min_rate_counts_per_s: finger speed at rSP = 0, motor counts per second.
        max_rate_counts_per_s: finger speed at rSP = 255.
        obstacles: finger name -> motor position (counts) where that finger meets an object
            while closing and stops. Fingers not named close freely to 255.
        start_positions: finger name -> motor position before activation (default 0).
    """

    activation_time_s: float = 0.5
    mode_change_time_s: float = 0.3
    min_rate_counts_per_s: float = 40.0
    max_rate_counts_per_s: float = 250.0
    obstacles: dict[str, float] = field(default_factory=dict)
    start_positions: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("activation_time_s", "mode_change_time_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected a non-negative number of seconds")
        if not 0 < self.min_rate_counts_per_s <= self.max_rate_counts_per_s:
            raise ValueError(
                "expected 0 < min_rate_counts_per_s <= max_rate_counts_per_s, got "
                f"{self.min_rate_counts_per_s}, {self.max_rate_counts_per_s}"
            )
        for what, table in (
            ("obstacles", self.obstacles),
            ("start_positions", self.start_positions),
        ):
            for name, pos in table.items():
                if name not in FINGERS:
                    raise ValueError(f"{what}: unknown finger {name!r}; expected one of {FINGERS}")
                if not 0 <= float(pos) <= 255:
                    raise ValueError(f"{what}[{name!r}] = {pos}: expected a position in 0..255")

    def rate(self, speed: int) -> float:
        """Finger speed in counts/s for an rSP value 0..255."""
        lo, hi = self.min_rate_counts_per_s, self.max_rate_counts_per_s
        return lo + (hi - lo) * speed / 255.0


def parse_obstacles(specs: list[str]) -> dict[str, float]:
    """``["A=120", "B=140"]`` -> ``{"A": 120.0, "B": 140.0}`` (command-line form)."""
    out: dict[str, float] = {}
    for spec in specs:
        name, sep, value = spec.partition("=")
        try:
            pos = float(value)
        except ValueError:
            pos = None
        if not sep or name.strip() not in FINGERS or pos is None:
            raise ValueError(
                f"obstacle {spec!r}: expected FINGER=POSITION with FINGER one of {FINGERS} and "
                "POSITION in 0..255, e.g. A=120"
            )
        out[name.strip()] = pos
    return out


@dataclass
class _Finger:
    position: float = 0.0
    obj: ObjectStatus = ObjectStatus.AT_REQUEST
    current: int = 0


class SimulatedGripper:
    """Device model of the Robotiq 3F register interface (thread-safe, clock injected).

    Args:
        config: rates, timings, obstacles.
        clock: seconds, monotonic (default ``time.monotonic``); the model advances to
            ``clock()`` whenever it is read or written.
    """

    def __init__(
        self,
        config: SimulatedGripperConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config or SimulatedGripperConfig()
        self._clock = clock
        self._lock = threading.Lock()
        self._now = clock()
        self._command = GripperCommand(activate=False)
        self._fingers = {
            n: _Finger(float(self.config.start_positions.get(n, 0.0))) for n in FINGERS
        }
        self._activated = False
        self._activation = ActivationStatus.RESET
        self._busy_until = 0.0  # end of an activation / mode change
        self._mode = GraspMode.BASIC
        self._fault = 0x00
        self._releasing = False

    # ---- register interface -------------------------------------------------------------
    def write_command(self, registers: list[int]) -> None:
        """Apply an 8-register command, as the gripper does on an FC16 write."""
        cmd = decode_command(registers)
        with self._lock:
            self._advance(self._clock())
            self._apply(cmd)

    def status_registers(self) -> list[int]:
        """The 8 status registers now (advances the model to ``clock()`` first): what a
        Modbus read answers, packed from the field values without building the typed status
        (:meth:`status` decodes these same registers)."""
        with self._lock:
            self._advance(self._clock())
            values = self._status_values()
        return bytes_to_registers(pack_fields(values, STATUS_FIELDS))

    def command_registers(self) -> list[int]:
        """The last command written (what a read of the command registers returns)."""
        from gripstate.hardware.robotiq_registers import encode_command

        with self._lock:
            return encode_command(self._command)

    def status(self) -> GripperStatus:
        with self._lock:
            self._advance(self._clock())
            return self._status()

    def set_obstacle(self, finger: str, position: float | None) -> None:
        """Place (or remove, with None) the object that stops ``finger`` while closing."""
        if finger not in FINGERS:
            raise ValueError(f"unknown finger {finger!r}; expected one of {FINGERS}")
        with self._lock:
            self._advance(self._clock())
            if position is None:
                self.config.obstacles.pop(finger, None)
            else:
                self.config.obstacles[finger] = float(position)

    # ---- model ----------------------------------------------------------------------------
    def _apply(self, cmd: GripperCommand) -> None:
        prev = self._command
        self._command = cmd
        if not cmd.activate:  # reset: stop and clear faults; an action now needs rACT first
            self._activated = False
            self._activation = ActivationStatus.RESET
            self._releasing = False
            self._fault = 0x07 if cmd.go else 0x00
            return
        if self._releasing or self._fault == 0x0F:
            return  # automatic release: only a reset (rACT = 0) gets out of it
        if cmd.auto_release:
            self._releasing = True
            self._fault = 0x0B
            return
        if not prev.activate:  # rising edge of rACT: the activation sequence starts
            self._activated = True
            self._activation = ActivationStatus.ACTIVATING
            self._busy_until = self._now + self.config.activation_time_s
            self._mode = cmd.mode
            self._fault = 0x00
        elif cmd.mode != self._mode and self._activation == ActivationStatus.DONE:
            self._mode = cmd.mode
            self._activation = ActivationStatus.MODE_CHANGE
            self._busy_until = self._now + self.config.mode_change_time_s
        if not cmd.go:
            if self._fault in (0x05, 0x06, 0x07):
                self._fault = 0x00
            return
        if self._activation == ActivationStatus.ACTIVATING:
            self._fault = 0x05  # action delayed until the activation completes
        elif self._activation == ActivationStatus.MODE_CHANGE:
            self._fault = 0x06  # action delayed until the mode change completes
        else:
            self._fault = 0x00
            for f in self._fingers.values():
                f.obj = ObjectStatus.MOVING

    def _finish_sequence(self) -> None:
        """Activation or mode change done: a delayed action (fault 0x05 / 0x06) starts now."""
        activating = self._activation == ActivationStatus.ACTIVATING
        self._activation = ActivationStatus.DONE
        if self._fault in (0x05, 0x06):
            self._fault = 0x00
        for f in self._fingers.values():
            if self._command.go:
                f.obj = ObjectStatus.MOVING
            elif activating:
                f.obj = ObjectStatus.AT_REQUEST
            f.current = 0

    def _targets(self) -> dict[str, tuple[float, int, int]]:
        """Finger -> (requested position, speed, force) under the current command."""
        out = {}
        for n in FINGERS:
            if n == "S" and not self._command.individual_scissor:
                f = self._fingers[n]
                out[n] = (f.position, 0, 0)  # the scissor holds unless commanded individually
                continue
            c = self._command.finger(n)
            out[n] = (float(c.position), c.speed, c.force)
        return out

    def _advance(self, now: float) -> None:
        dt = max(0.0, now - self._now)
        self._now = max(self._now, now)
        if dt == 0.0 or not self._command.activate:
            return
        if self._releasing:
            rate = self.config.max_rate_counts_per_s
            for f in self._fingers.values():
                f.position = max(0.0, f.position - rate * dt)
                f.current = _MOVING_CURRENT if f.position > 0 else 0
            if all(f.position == 0.0 for f in self._fingers.values()):
                self._releasing = False
                self._fault = 0x0F
                self._activated = False
                self._activation = ActivationStatus.RESET
            return
        if self._activation == ActivationStatus.ACTIVATING:  # the fingers open fully
            start = now - dt
            rate = self.config.max_rate_counts_per_s
            widest = max(self._fingers[n].position for n in ("A", "B", "C"))
            done_at = max(self._busy_until, start + widest / rate)
            moving_dt = min(dt, max(0.0, done_at - start))
            for n in ("A", "B", "C"):
                f = self._fingers[n]
                f.position = max(0.0, f.position - rate * moving_dt)
            if now < done_at:
                return
            self._finish_sequence()
            dt = now - done_at  # the rest of the interval is spent on the (delayed) action
        elif self._activation == ActivationStatus.MODE_CHANGE:
            busy_dt = min(dt, max(0.0, self._busy_until - (now - dt)))
            if now < self._busy_until:
                return
            self._finish_sequence()
            dt -= busy_dt
        if dt <= 0.0 or self._activation != ActivationStatus.DONE:
            return
        if not self._command.go or self._fault in (0x05, 0x06):
            for f in self._fingers.values():
                f.current = 0
            return
        for n, (target, speed, force) in self._targets().items():
            self._move_finger(n, target, speed, force, dt)

    def _move_finger(self, name: str, target: float, speed: int, force: int, dt: float) -> None:
        f = self._fingers[name]
        if f.obj != ObjectStatus.MOVING:
            if f.obj == ObjectStatus.CONTACT_CLOSING and target <= f.position:
                f.obj = ObjectStatus.MOVING  # the request moved back: the finger opens again
            elif f.obj == ObjectStatus.AT_REQUEST and abs(target - f.position) > _AT_POSITION_TOL:
                f.obj = ObjectStatus.MOVING
            else:
                return
        step = self.config.rate(speed) * dt
        obstacle = self.config.obstacles.get(name)
        if target > f.position:
            new = min(target, f.position + step)
            if obstacle is not None and f.position <= obstacle < target and new >= obstacle:
                f.position = obstacle
                f.obj = ObjectStatus.CONTACT_CLOSING
                f.current = max(_MOVING_CURRENT, round(force * 0.8))
                return
        else:
            new = max(target, f.position - step)
        f.position = new
        f.current = _MOVING_CURRENT
        if abs(new - target) < _AT_POSITION_TOL:
            f.position = target
            f.obj = ObjectStatus.AT_REQUEST
            f.current = 0

    def _status(self) -> GripperStatus:
        return decode_status(bytes_to_registers(pack_fields(self._status_values(), STATUS_FIELDS)))

    def _status_values(self) -> dict[str, int]:
        """The status fields now (gACT ... gCUS), from the model's state."""
        # gGTO is 0 while an activation, mode change or automatic release runs (section 4.5).
        go = (
            self._command.go
            and self._command.activate
            and self._activation == ActivationStatus.DONE
            and not self._releasing
        )
        values: dict[str, int] = {}
        abc = []
        for n, f in self._fingers.items():
            obj = f.obj if go else ObjectStatus.MOVING  # gDT is 0 unless gGTO = 1
            values[f"gDT{n}"] = int(obj)
            values[f"gPR{n}"] = self._command.fingers[n].position  # the rPR byte as written
            values[f"gPO{n}"] = int(round(f.position))
            values[f"gCU{n}"] = min(255, int(f.current))
            if n in ("A", "B", "C"):
                abc.append(obj)
        if not go or any(o == ObjectStatus.MOVING for o in abc):
            motion = MotionStatus.MOVING  # gSTA 0 (only meaningful with gGTO = 1)
        elif all(o == ObjectStatus.AT_REQUEST for o in abc):
            motion = MotionStatus.AT_REQUEST
        elif all(o != ObjectStatus.AT_REQUEST for o in abc):
            motion = MotionStatus.ALL_STOPPED
        else:
            motion = MotionStatus.SOME_STOPPED
        releasing = self._releasing or self._fault == 0x0F
        values.update(
            gACT=int(self._command.activate and (self._activated or releasing)),
            gMOD=int(self._mode),
            gGTO=int(go),
            gIMC=int(ActivationStatus.RESET if releasing else self._activation),
            gSTA=int(motion),
            gFLT=self._fault,
        )
        return values

    # ---- Modbus datastore hook ------------------------------------------------------------
    async def modbus_action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> None:
        """pymodbus ``SimDevice.action``: keep the register block in step with the model."""
        offset = address - start_address
        if function_code in (_FC_WRITE_MULTIPLE, _FC_WRITE_SINGLE) and set_values is not None:
            if address in (TCP_COMMAND_ADDRESS, RTU_COMMAND_ADDRESS):
                base = offset
                block = list(registers[base : base + N_REGISTERS])
                block[: len(set_values)] = [int(v) for v in set_values]
                self.write_command(block)
            return None
        status_address = (
            TCP_STATUS_ADDRESS if function_code == _FC_READ_INPUT else RTU_STATUS_ADDRESS
        )
        if function_code in (_FC_READ_INPUT, _FC_READ_HOLDING):
            if function_code == _FC_READ_HOLDING and address != RTU_STATUS_ADDRESS:
                return None  # a read of the command block: the stored registers answer
            base = status_address - start_address
            registers[base : base + N_REGISTERS] = self.status_registers()
        return None


def _sim_device(gripper: SimulatedGripper):
    from pymodbus.simulator import DataType, SimData, SimDevice

    def regs(address: int) -> SimData:
        return SimData(address, count=N_REGISTERS, values=0, datatype=DataType.REGISTERS)

    bits = [SimData(0, count=16, values=False, datatype=DataType.BITS)]
    holding = [regs(TCP_COMMAND_ADDRESS), regs(RTU_COMMAND_ADDRESS), regs(RTU_STATUS_ADDRESS)]
    inputs = [regs(TCP_STATUS_ADDRESS)]
    # id 0 answers every unit id (TCP drivers use 0, 2 or 9; RTU uses 9).
    return SimDevice(
        id=0, simdata=(bits, list(bits), holding, inputs), action=gripper.modbus_action
    )


class SimulatedGripperServer:
    """A Modbus TCP (or RTU) server in a background thread that answers as a Robotiq 3F.

    Use as a context manager; ``port=0`` picks a free port (read it from ``.port``)::

        with SimulatedGripperServer(SimulatedGripper(), port=0) as server:
            gripper = RobotiqGripper.tcp("127.0.0.1", server.port)

    With ``serial_port`` (a device path, e.g. one end of a
    :class:`~gripstate.hardware.ptys.PtyPair`) it serves Modbus RTU there instead, at
    ``baudrate`` 8N1 (the gripper's 115200 by default), answering every unit id.
    """

    def __init__(
        self,
        gripper: SimulatedGripper | None = None,
        host: str = "127.0.0.1",
        port: int = 5020,
        serial_port: str | None = None,
        baudrate: int = 115200,
    ) -> None:
        self.gripper = gripper or SimulatedGripper()
        self.host = host
        self.port = port
        self.serial_port = serial_port
        self.baudrate = baudrate
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    @property
    def where(self) -> str:
        """The address clients use: ``tcp://HOST:PORT`` or ``rtu://DEVICE``."""
        if self.serial_port is not None:
            return f"rtu://{self.serial_port}"
        return f"tcp://{self.host}:{self.port}"

    async def _main(self) -> None:
        from pymodbus.server import ModbusSerialServer, ModbusTcpServer

        try:
            if self.serial_port is not None:
                self._server = ModbusSerialServer(
                    _sim_device(self.gripper),
                    port=self.serial_port,
                    baudrate=self.baudrate,
                    bytesize=8,
                    parity="N",
                    stopbits=1,
                    timeout=1,
                )
                await self._server.serve_forever(background=True)
                if self._server.transport is None:
                    raise OSError(f"cannot open {self.serial_port}")
            else:
                self._server = ModbusTcpServer(
                    _sim_device(self.gripper), address=(self.host, self.port)
                )
                await self._server.serve_forever(background=True)
                if self._server.transport is None:
                    raise OSError(f"cannot listen on {self.host}:{self.port}")
                self.port = self._server.transport.sockets[0].getsockname()[1]
        except BaseException as e:  # reported to the starting thread
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        await self._server.serving

    def _run(self) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._main())
        finally:
            self._loop.close()

    def start(self, timeout_s: float = 5.0) -> SimulatedGripperServer:
        """Start serving in a daemon thread; returns once the port is listening."""
        self._thread = threading.Thread(target=self._run, name="sim-gripper", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError(f"simulated gripper server did not start within {timeout_s} s")
        if self._error is not None:
            raise OSError(
                f"simulated gripper server could not listen on {self.where}: {self._error}"
            ) from self._error
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        if self._loop is None or self._server is None or self._thread is None:
            return
        if self._thread.is_alive():
            fut = asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop)
            fut.result(timeout_s)
            self._thread.join(timeout_s)
        self._thread = None

    def __enter__(self) -> SimulatedGripperServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def serve_forever(self) -> None:
        """Block the calling thread until interrupted (Ctrl-C); starts the server if needed."""
        if self._thread is None:
            self.start()
        try:
            while self._thread is not None and self._thread.is_alive():
                self._thread.join(0.5)
        finally:
            self.stop()
