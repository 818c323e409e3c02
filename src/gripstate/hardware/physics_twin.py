"""The physics twin on the wire: the MuJoCo grasp behind the simulated gripper's Modbus server.

``gripstate gripper serve-sim --physics`` serves :class:`PhysicsTwinGripper`, the register
model of :class:`~gripstate.hardware.simulated.SimulatedGripper` (activation, mode changes,
faults, echoes, automatic release: the manual's behaviour, unchanged) whose fingers are those
of a :class:`gripstate.sim.twin.GraspTwin` instead of the kinematic ones:

* the requests written over Modbus (rPR, rSP, rFR per finger, or finger A's for all with
  rICF = 0) drive the twin's motors (its motor law is in :mod:`gripstate.sim.twin`); an
  activation or an automatic release opens the fingers at full speed; without rGTO the motors
  hold;
* gPO, gCU and gDT come from the physics at the last control tick (4 ms), so gSTA too;
* the scissor axis stays kinematic (the twin has no scissor joint);
* the physics is paced to the wall clock: a background thread steps it whenever a control tick
  is due (:meth:`PhysicsTwinGripper.pace`) and holds the register lock only to turn the
  registers into the motors' requests and to publish the tick's result, never during the
  physics step, so a Modbus read answers at once with the state of the tick that ended last,
  as the gripper's own controller answers between its control ticks (a read that stepped the
  physics itself, as an earlier form did, waited up to a tick of physics; without a pacing
  thread, e.g. on a fake clock in tests, ``read_steps=True`` keeps that form);
* every sensor period (20 ms of simulated time) the raw taxel counts go out as the taxel
  board's line protocol (:func:`gripstate.hardware.taxels.format_line`) to a TCP client
  (:class:`TaxelLineServer`, read by ``gripstate live --taxels socket://HOST:PORT``) or a
  pseudo-terminal (:class:`TaxelPtyWriter`, read as a serial device);
* every control tick's true joint angles go to a truth file (:class:`gripstate.sim.twin.
  TruthWriter`) with the Unix time that state stands for: tick k stands for ``wall0 + k *
  control_period``, the wall clock read beside the monotonic clock when the twin started.

Lines that a slow taxel client does not take are dropped (counted), never queued: the physics
never waits for a reader.

This module imports :mod:`gripstate.sim` (hardware -> sim); the simulator never imports the
hardware package, so no cycle arises (a layering test checks it).
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gripstate.hardware.addresses import AddressError, parse_host_port
from gripstate.hardware.robotiq_registers import ActivationStatus, ObjectStatus
from gripstate.hardware.simulated import (
    SimulatedGripper,
    SimulatedGripperConfig,
    SimulatedGripperServer,
)
from gripstate.hardware.taxels import PROTOCOL_VERSION, format_line
from gripstate.sim.twin import GraspTwin, TruthWriter, TwinConfig, is_truth_file

__all__ = [
    "PhysicsTwinGripper",
    "TaxelLineServer",
    "TaxelPtyWriter",
    "PhysicsTwinServer",
    "parse_taxel_output",
]

BANNER = f"# gripstate-taxels v{PROTOCOL_VERSION} (physics twin)\n".encode("ascii")
_STATUS = {
    "moving": ObjectStatus.MOVING,
    "contact_closing": ObjectStatus.CONTACT_CLOSING,
    "at_request": ObjectStatus.AT_REQUEST,
}
_OPEN_SLACK_COUNTS = 2  # reported within this of the rest position = fully open
_FULL = 255


class PhysicsTwinGripper(SimulatedGripper):
    """A :class:`SimulatedGripper` whose fingers A, B, C are a :class:`GraspTwin`.

    Args:
        twin: the physics (made by the caller; its time starts now).
        config: register-model timings (activation, mode change); its rates and obstacles are
            not used for A, B, C (the physics decides).
        clock: monotonic seconds (the pacing clock).
        wall_clock: Unix seconds, read once beside ``clock`` to stamp the truth.
        truth: where each tick's truth goes (None: nowhere).
        on_sample: called with ``(adc (F, S) counts, unix time)`` at each taxel sample.
        read_steps: every register read or write first steps the physics up to ``clock()``
            (for a caller without a pacing thread, e.g. a fake clock); False: only
            :meth:`pace` steps it, and reads answer with the last finished tick at once.
    """

    def __init__(
        self,
        twin: GraspTwin,
        config: SimulatedGripperConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        truth: TruthWriter | None = None,
        on_sample: Callable[[np.ndarray, float], None] | None = None,
        read_steps: bool = True,
    ) -> None:
        super().__init__(config, clock)
        self.read_steps = read_steps
        self.twin = twin
        self.truth = truth
        self.on_sample = on_sample
        self._t0 = self._now
        self._wall0 = wall_clock()
        self._open_g = twin.reported_g()
        self._names = list(twin.hand.finger_names)
        self._last_request: tuple | str | None = None
        self._sync()

    def wall_time_of_tick(self, step: int) -> float:
        """The Unix time the state after control tick ``step`` stands for."""
        return self._wall0 + step * self.twin.dt_s

    def _tick_start(self, step: int) -> float:
        """The clock time (s) at which control tick ``step`` starts (and tick ``step - 1``
        ends)."""
        return self._t0 + step * self.twin.dt_s

    def _tick_due(self) -> bool:
        """Whether the tick after the last finished one has ended by ``_now``."""
        return self._tick_start(self.twin.step_index + 1) <= self._now + 1e-12

    def pace(self) -> float:
        """Step the physics up to the clock now; returns when the next tick is due (clock s).

        For one pacing thread with ``read_steps=False``: the lock is held to read the
        registers into the motors' requests (:meth:`_drive`) and to publish the tick's result
        (:meth:`_sync`), not during the physics step, so reads and writes never wait for one.
        Only this thread touches the twin then."""
        twin = self.twin
        while True:
            with self._lock:
                self._now = max(self._now, self._clock())
                if not self._tick_due():
                    return self._tick_start(twin.step_index + 1)
                self._drive(self._tick_start(twin.step_index))
            adc = twin.step()  # the physics, outside the lock
            with self._lock:
                self._sync()
            self._publish(adc)

    # ---- the register model's time step, with physics fingers -----------------------------
    def _advance(self, now: float) -> None:
        """With ``read_steps``, a read or write steps the physics up to ``now`` (under the
        caller's lock); otherwise the pacing thread does, and this only moves the clock."""
        self._now = max(self._now, now)
        if not self.read_steps:
            return
        twin = self.twin
        while self._tick_due():
            self._drive(self._tick_start(twin.step_index))
            adc = twin.step()
            self._sync()
            self._publish(adc)

    def _publish(self, adc: np.ndarray | None) -> None:
        """The truth of the tick that just ended, and its taxel sample when there is one."""
        wall = self.wall_time_of_tick(self.twin.step_index)
        if self.truth is not None:
            self.truth.tick(self.twin, wall, adc)
        if adc is not None and self.on_sample is not None:
            self.on_sample(adc, wall)

    def _open_all(self) -> None:
        n = len(self._names)
        self._request(np.zeros(n), np.full(n, _FULL), np.full(n, _FULL))

    def _is_open(self) -> bool:
        return bool(
            np.all(self.twin.g_cmd <= self.twin.hand.motor_open + 1e-9)
            and np.all(self.twin.reported_g() <= self._open_g + _OPEN_SLACK_COUNTS)
        )

    def _request(self, position: np.ndarray, speed: np.ndarray, force: np.ndarray) -> None:
        key = (tuple(position), tuple(speed), tuple(force))
        if key == self._last_request:
            return
        self._last_request = key
        self.twin.command(position, speed, force)
        if self.truth is not None:
            self.truth.command(self.twin, self.wall_time_of_tick(self.twin.step_index))

    def _hold(self) -> None:
        if self._last_request == "hold":
            return
        self._last_request = "hold"
        self.twin.hold()
        if self.truth is not None:
            self.truth.command(self.twin, self.wall_time_of_tick(self.twin.step_index))

    def _drive(self, t: float) -> None:
        """Set the twin's motor requests from the register state at clock time ``t``."""
        cmd = self._command
        if not cmd.activate:
            self._hold()
            return
        if self._releasing:
            self._open_all()
            if self._is_open():
                self._releasing = False
                self._fault = 0x0F
                self._activated = False
                self._activation = ActivationStatus.RESET
            return
        if self._activation == ActivationStatus.ACTIVATING:
            self._open_all()
            if t >= self._busy_until and self._is_open():
                self._finish_sequence()
            else:
                return
        elif self._activation == ActivationStatus.MODE_CHANGE:
            if t < self._busy_until:
                self._hold()
                return
            self._finish_sequence()
        if self._activation != ActivationStatus.DONE:
            self._hold()
            return
        if not cmd.go or self._fault in (0x05, 0x06):
            self._hold()
            return
        targets = self._targets()
        self._request(
            np.array([targets[n][0] for n in self._names], dtype=np.float64),
            np.array([targets[n][1] for n in self._names], dtype=np.float64),
            np.array([targets[n][2] for n in self._names], dtype=np.float64),
        )
        target, speed, force = targets["S"]
        self._move_finger("S", target, speed, force, self.twin.dt_s)

    def _sync(self) -> None:
        for name, state in zip(self._names, self.twin.fingers(), strict=True):
            f = self._fingers[name]
            f.position = float(state.position)
            f.current = state.current
            f.obj = _STATUS[state.status]


class TaxelLineServer:
    """Sends taxel lines to every TCP client connected to ``host:port`` (``port=0``: a free
    one, read ``.port``); new clients get the boot banner first. Never blocks: a line a client
    cannot take now is dropped for that client (counted in ``dropped``)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.sock = socket.create_server((host, port))
        self.sock.setblocking(False)
        self.host = host
        self.port = self.sock.getsockname()[1]
        self.clients: list[socket.socket] = []
        self.dropped = 0
        self.sent = 0

    @property
    def where(self) -> str:
        """The address a taxel reader uses: ``socket://HOST:PORT``."""
        return f"socket://{self.host}:{self.port}"

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, OSError):
                return
            conn.setblocking(False)
            with contextlib.suppress(OSError):
                conn.send(BANNER)
            self.clients.append(conn)

    def send(self, line: bytes) -> None:
        self._accept()
        for conn in list(self.clients):
            try:
                if conn.send(line) < len(line):
                    self.dropped += 1  # a part went: the reader skips the cut line
                else:
                    self.sent += 1
            except BlockingIOError:
                self.dropped += 1
            except OSError:
                self.clients.remove(conn)
                conn.close()

    def close(self) -> None:
        for conn in self.clients:
            conn.close()
        self.clients.clear()
        self.sock.close()


class TaxelPtyWriter:
    """Sends taxel lines into one end of a pseudo-terminal pair; readers open ``.where`` (the
    other end) as a serial device. Never blocks (a full line buffer drops the line)."""

    def __init__(self) -> None:
        from gripstate.hardware.ptys import PtyPair

        self.pair = PtyPair()
        self._fd = os.open(self.pair.a, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self.dropped = 0
        self.sent = 0
        self.send(BANNER)

    @property
    def where(self) -> str:
        return self.pair.b

    def send(self, line: bytes) -> None:
        try:
            os.write(self._fd, line)
            self.sent += 1
        except (BlockingIOError, OSError):
            self.dropped += 1

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self._fd)
        self.pair.close()


def parse_taxel_output(spec: str) -> tuple[str, str | None, int | None]:
    """``"pty"`` -> ("pty", None, None); ``"tcp://HOST:PORT"`` -> ("tcp", HOST, PORT).

    Raises:
        AddressError: anything else (the message names the option and the forms).
    """
    if spec == "pty":
        return "pty", None, None
    try:
        hp = parse_host_port(spec, "--taxels", ("tcp",), None)
    except AddressError as e:
        raise AddressError(f"{e}; or 'pty'") from None
    return "tcp", hp.host, hp.port


class PhysicsTwinServer:
    """The physics twin behind a Modbus server, its taxel stream and its truth file.

    Use as a context manager (or ``start()`` / ``stop()``)::

        with PhysicsTwinServer(TwinConfig(object_name="soda_can"), port=0,
                               taxels=("tcp", "127.0.0.1", 0), truth_path="truth.jsonl") as s:
            gripper_url, taxel_url = s.where, s.taxels_where

    Args:
        twin_config: what to simulate.
        host, port: Modbus TCP address (``port=0``: a free one).
        serial_port: serve Modbus RTU on this device instead.
        taxels: ``("tcp", HOST, PORT)``, ``("pty", None, None)`` or None (no taxel stream).
        truth_path: the truth file (None: not written).
        overwrite: replace an existing truth file (only a truth file).
        activation_time_s: the register model's activation time.
    """

    def __init__(
        self,
        twin_config: TwinConfig | None = None,
        host: str = "127.0.0.1",
        port: int = 5020,
        serial_port: str | None = None,
        taxels: tuple[str, str | None, int | None] | None = ("tcp", "127.0.0.1", 0),
        truth_path: str | os.PathLike[str] | None = None,
        overwrite: bool = False,
        activation_time_s: float = 0.5,
    ) -> None:
        self.twin_config = twin_config or TwinConfig()
        self.host, self.port, self.serial_port = host, port, serial_port
        self.taxels_spec = taxels
        self.truth_path = None if truth_path is None else Path(truth_path)
        self.overwrite = overwrite
        self.activation_time_s = activation_time_s
        self.gripper: PhysicsTwinGripper | None = None
        self.taxel_out: TaxelLineServer | TaxelPtyWriter | None = None
        self.truth: TruthWriter | None = None
        self._server: SimulatedGripperServer | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    @property
    def where(self) -> str:
        assert self._server is not None
        return self._server.where

    @property
    def taxels_where(self) -> str | None:
        return None if self.taxel_out is None else self.taxel_out.where

    def start(self) -> PhysicsTwinServer:
        twin = GraspTwin(self.twin_config)
        backup = None  # an earlier truth that --overwrite replaces: kept until the server runs
        try:
            if self.truth_path is not None:
                path = Path(self.truth_path)
                if self.overwrite and is_truth_file(path):
                    backup = path.with_name(f".{path.name}.old")
                    os.replace(path, backup)
                self.truth = TruthWriter(self.truth_path, twin, overwrite=self.overwrite)
            if self.taxels_spec is not None:
                kind, host, port = self.taxels_spec
                if kind == "pty":
                    self.taxel_out = TaxelPtyWriter()
                else:
                    self.taxel_out = TaxelLineServer(host or "127.0.0.1", port or 0)
            out = self.taxel_out
            self.gripper = PhysicsTwinGripper(
                twin,
                SimulatedGripperConfig(activation_time_s=self.activation_time_s),
                truth=self.truth,
                on_sample=None if out is None else (lambda adc, wall: out.send(format_line(adc))),
                read_steps=False,  # the pacing thread below steps the physics
            )
            self._server = SimulatedGripperServer(
                self.gripper, host=self.host, port=self.port, serial_port=self.serial_port
            )
            self._server.start()
        except BaseException:
            self._close_outputs()
            if self.truth is not None and self.truth_path is not None:
                # nothing ran: a header-only truth file would only block the next start
                Path(self.truth_path).unlink(missing_ok=True)
                self.truth = None
            if backup is not None:  # and the earlier truth is back where it was
                os.replace(backup, self.truth_path)
            raise
        if backup is not None:
            backup.unlink(missing_ok=True)
        self._thread = threading.Thread(target=self._pace, name="physics-twin", daemon=True)
        self._thread.start()
        return self

    def _pace(self) -> None:
        assert self.gripper is not None
        try:
            while not self._stop.is_set():
                due = self.gripper.pace()
                self._stop.wait(max(0.0, due - time.monotonic()))
        except BaseException as e:  # noqa: BLE001 - reported by serve_forever / stop
            self.error = e

    def _close_outputs(self) -> None:
        for part in (self.taxel_out, self.truth):
            if part is not None:
                with contextlib.suppress(OSError):
                    part.close()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
        self._close_outputs()

    def serve_forever(self) -> None:
        """Block until interrupted (Ctrl-C) or the physics fails; then stop."""
        try:
            while self._thread is not None and self._thread.is_alive():
                self._thread.join(0.5)
            if self.error is not None:
                raise RuntimeError(f"physics twin stopped: {self.error}") from self.error
        finally:
            self.stop()

    def __enter__(self) -> PhysicsTwinServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
