"""``gripstate gripper status|activate|move|serve-sim`` and ``gripstate live``.

The gripper address is a URL: ``tcp://HOST[:PORT]`` (Modbus TCP, default port 502; the factory
address is 192.168.1.11) or ``rtu:///dev/ttyUSB0`` (Modbus RTU, 115200 8N1, unit 9). The
simulated gripper (``gripstate gripper serve-sim``) listens on ``tcp://127.0.0.1:5020``.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import typer

from gripstate.scripts._common import (
    console,
    non_negative_float,
    positive_float,
    redact,
    user_errors,
)

DEFAULT_GRIPPER = "tcp://192.168.1.11:502"

gripper_app = typer.Typer(
    help="Talk to a Robotiq 3-Finger gripper over Modbus (or to the simulated one).",
    no_args_is_help=True,
)

GripperOpt = typer.Option(
    DEFAULT_GRIPPER,
    "--gripper",
    "-g",
    help="tcp://HOST[:PORT] (Modbus TCP) or rtu:///dev/ttyUSB0 (Modbus RTU, unit 9).",
)
TimeoutOpt = typer.Option(
    1.0, "--io-timeout", callback=positive_float, help="Modbus reply timeout, seconds."
)


@contextlib.contextmanager
def hardware_errors() -> Iterator[None]:
    """Bad addresses, unreachable gripper, faults, bad taxel lines: one message, exit 2
    (:func:`~gripstate.scripts._common.user_errors`, with the gripper's own errors)."""
    import logging

    from gripstate.hardware.robotiq import GripperError

    # pymodbus logs connection failures itself; our errors already say what went wrong.
    logging.getLogger("pymodbus.logging").setLevel(logging.CRITICAL)
    with user_errors(GripperError):
        yield


_LIVE_LINE_KEYS = frozenset({"grasp", "sample", "tick", "estimator", "q"})


def _check_lines_output(out: Path, overwrite: bool) -> None:
    """``live --out``: a new file, an empty one or a device or pipe (``/dev/null``) is written;
    an existing file only with ``--overwrite`` and only when its first line is a sample that
    ``gripstate live`` wrote (anything else is refused, and nothing is changed)."""
    if not out.exists():
        return
    if out.is_dir():
        raise ValueError(f"{out}: is a folder; --out takes a file for the JSON lines")
    if not out.is_file() or out.stat().st_size == 0:
        return
    if not overwrite:
        raise ValueError(
            f"{out}: already exists (pass --overwrite to replace the JSON lines of an earlier "
            "`gripstate live` there)"
        )
    try:
        with out.open("rb") as f:
            first = json.loads(f.readline(1 << 20))
    except (OSError, ValueError):
        first = None
    if not (isinstance(first, dict) and _LIVE_LINE_KEYS <= first.keys()):
        raise ValueError(
            f"{out}: exists and is not JSON lines written by `gripstate live`; refusing to "
            "replace it (nothing was changed: choose another --out, or move it away yourself)"
        )


def _open_gripper(url: str, io_timeout_s: float):
    from gripstate.hardware.robotiq import RobotiqGripper

    return RobotiqGripper.from_url(url, timeout_s=io_timeout_s).connect()


def _print_status(status, as_json: bool) -> None:
    if as_json:
        fingers = {
            n: {
                "requested": f.requested,
                "position": f.position,
                "current": f.current,
                "object": f.object.name.lower(),
            }
            for n, f in status.fingers.items()
        }
        typer.echo(
            json.dumps(
                {
                    "activated": status.activated,
                    "mode": status.mode.name.lower(),
                    "go": status.go,
                    "activation": status.activation.name.lower(),
                    "motion": status.motion.name.lower(),
                    "fault": status.fault,
                    "fault_message": status.fault_message,
                    "fingers": fingers,
                }
            )
        )
        return
    from rich.table import Table

    console.print(
        f"activated {status.activated}, mode {status.mode.name.lower()}, go {status.go}, "
        f"gIMC {status.activation.name.lower()}, gSTA {status.motion.name.lower()}, "
        f"fault {status.fault_message}",
        highlight=False,
    )
    table = Table("finger", "position", "requested", "current", "object")
    for n, f in status.fingers.items():
        table.add_row(n, str(f.position), str(f.requested), str(f.current), f.object.name.lower())
    console.print(table)


@gripper_app.command("status")
def status_cmd(
    gripper: str = GripperOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the status as one JSON object."),
    io_timeout: float = TimeoutOpt,
) -> None:
    """Read and decode the gripper's status registers."""
    with hardware_errors(), _open_gripper(gripper, io_timeout) as g:
        _print_status(g.status(), as_json)


@gripper_app.command("activate")
def activate_cmd(
    gripper: str = GripperOpt,
    mode: str = typer.Option("basic", help="Grasping mode: basic, pinch, wide or scissor."),
    timeout: float = typer.Option(
        20.0, callback=positive_float, help="Seconds to wait for the activation to finish."
    ),
    io_timeout: float = TimeoutOpt,
) -> None:
    """Reset and activate the gripper (the fingers move: keep the hand clear)."""
    with hardware_errors(), _open_gripper(gripper, io_timeout) as g:
        status = g.activate(timeout_s=timeout, mode=mode)
        console.print(f"[green]activated[/] ({status.summary()})", highlight=False)


@gripper_app.command("move")
def move_cmd(
    position: int = typer.Argument(..., help="0 = open .. 255 = closed."),
    gripper: str = GripperOpt,
    speed: int = typer.Option(255, help="0..255."),
    force: int = typer.Option(0, help="0..255."),
    finger: str | None = typer.Option(
        None, help="A, B, C (one finger, individual control) or S (scissor); default all."
    ),
    wait: bool = typer.Option(True, help="Wait until the fingers stop and print the status."),
    timeout: float = typer.Option(
        10.0, callback=positive_float, help="Seconds to wait with --wait."
    ),
    io_timeout: float = TimeoutOpt,
) -> None:
    """Move all fingers (or one) to a position; the gripper must be activated."""
    with hardware_errors(), _open_gripper(gripper, io_timeout) as g:
        g.resume()
        status = g.move(position, speed, force, finger=finger, wait=wait, timeout_s=timeout)
        if status is not None:
            _print_status(status, as_json=False)


@gripper_app.command("serve-sim")
def serve_sim_cmd(
    host: str = typer.Option("127.0.0.1", help="Interface to listen on."),
    port: int = typer.Option(5020, help="TCP port (502 needs root)."),
    obstacle: list[str] = typer.Option(
        [], help="FINGER=POSITION: the finger stops there while closing, e.g. A=120. Repeatable."
    ),
    activation_time: float = typer.Option(0.5, help="Simulated activation time, seconds."),
    rtu: str | None = typer.Option(
        None,
        help="Serve Modbus RTU (115200 8N1, any unit id) on this serial device instead of TCP; "
        "'pty' makes a pseudo-terminal pair and prints the device to give clients.",
    ),
    physics: bool = typer.Option(
        False,
        "--physics",
        help="Run the MuJoCo grasp simulation behind the server (the physics twin): the "
        "motors follow the requests, the taxels go out as the board's lines, the truth to "
        "--truth.",
    ),
    object_name: str | None = typer.Option(
        None, "--object", help="--physics: the object in front of the hand (or 'none')."
    ),
    seed: int | None = typer.Option(None, min=0, help="--physics: the simulator seed (default 0)."),
    taxels: str | None = typer.Option(
        None,
        "--taxels",
        help="--physics: where the taxel lines go: tcp://HOST:PORT (read with "
        "--taxels socket://HOST:PORT) or 'pty' (a pseudo-terminal; the device is printed). "
        "Default tcp://127.0.0.1:5021.",
    ),
    truth: Path | None = typer.Option(
        None, help="--physics: the truth file (JSON lines), default twin-truth.jsonl."
    ),
    fixed_object: bool = typer.Option(False, help="--physics: weld the object in place."),
    overwrite: bool = typer.Option(False, help="--physics: replace an existing truth file."),
) -> None:
    """Serve a simulated Robotiq 3F over Modbus TCP (or RTU) until Ctrl-C.

    With --physics the fingers are the MuJoCo grasp simulation, paced to the wall clock.
    """
    if physics:
        with hardware_errors():
            _serve_physics(
                host,
                port,
                rtu,
                activation_time,
                obstacle,
                object_name,
                seed,
                taxels,
                truth,
                fixed_object,
                overwrite,
            )
        return
    given = {
        "--object": object_name,
        "--seed": seed,
        "--taxels": taxels,
        "--truth": truth,
        "--fixed-object": fixed_object or None,
        "--overwrite": overwrite or None,
    }
    needless = [k for k, v in given.items() if v is not None]
    if needless:
        console.print(f"[bold red]error:[/] {', '.join(needless)} need --physics", highlight=False)
        raise typer.Exit(2)
    from gripstate.hardware.simulated import (
        SimulatedGripper,
        SimulatedGripperConfig,
        SimulatedGripperServer,
        parse_obstacles,
    )

    with hardware_errors(), contextlib.ExitStack() as stack:
        config = SimulatedGripperConfig(
            activation_time_s=activation_time, obstacles=parse_obstacles(obstacle)
        )
        device, client_device = rtu, rtu
        if rtu == "pty":
            from gripstate.hardware.ptys import PtyPair

            pair = stack.enter_context(PtyPair())
            device, client_device = pair.a, pair.b
        server = SimulatedGripperServer(
            SimulatedGripper(config), host=host, port=port, serial_port=device
        )
        server.start()
        where = f"rtu://{client_device}" if rtu else server.where
        console.print(
            f"simulated Robotiq 3F on {where} "
            f"(obstacles {config.obstacles or 'none'}); Ctrl-C stops",
            highlight=False,
        )
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            pass
        finally:
            server.stop()


def _serve_physics(
    host: str,
    port: int,
    rtu: str | None,
    activation_time: float,
    obstacle: list[str],
    object_name: str | None,
    seed: int | None,
    taxels: str | None,
    truth: Path | None,
    fixed_object: bool,
    overwrite: bool,
) -> None:
    from gripstate.hardware.physics_twin import PhysicsTwinServer, parse_taxel_output
    from gripstate.sim.twin import TwinConfig

    if obstacle:
        raise ValueError("--obstacle: with --physics the object stops the fingers; use --object")
    spec = parse_taxel_output(taxels or "tcp://127.0.0.1:5021")
    config = TwinConfig(
        object_name=object_name or TwinConfig.object_name,
        seed=0 if seed is None else seed,
        fixed_object=fixed_object,
    )
    truth_path = truth or Path("twin-truth.jsonl")
    with contextlib.ExitStack() as stack:
        device, client_device = rtu, rtu
        if rtu == "pty":
            from gripstate.hardware.ptys import PtyPair

            pair = stack.enter_context(PtyPair())
            device, client_device = pair.a, pair.b
        server = PhysicsTwinServer(
            config,
            host=host,
            port=port,
            serial_port=device,
            taxels=spec,
            truth_path=truth_path,
            overwrite=overwrite,
            activation_time_s=activation_time,
        )
        server.start()
        where = f"rtu://{client_device}" if rtu else server.where
        console.print(
            f"physics twin ({config.object_name}, seed {config.seed}) on {where}; taxels on "
            f"{server.taxels_where}; truth to {truth_path}; Ctrl-C stops",
            highlight=False,
        )
        try:
            with signals_as_interrupt():
                server.serve_forever()
        except KeyboardInterrupt:
            pass
        finally:
            server.stop()
            warning = physics_failure_warning(server.truth, truth_path)
            if warning:
                console.print(warning, highlight=False)


def physics_failure_warning(truth: object, truth_path: Path) -> str | None:
    """The line ``serve-sim --physics`` prints at its end when the physics blew up on some
    control ticks (``truth``: its :class:`~gripstate.sim.twin.TruthWriter`, or None)."""
    failures = int(getattr(truth, "physics_failures", 0) or 0)
    if not failures:
        return None
    return (
        f"warning: {failures} control tick(s) of the physics left the hand's joint limits (a "
        f"contact blow-up); {truth_path} flags them 'physics_failure' and gives them no truth"
    )


@contextlib.contextmanager
def signals_as_interrupt() -> Iterator[None]:
    """SIGTERM (timeout, systemd, ROS 2 launch) and SIGHUP (a closed terminal) end the session
    like Ctrl-C: the loop stops, the recording is finalised. SIGINT too, also when the process
    was started with it ignored (a shell's background job, `cmd &`, ignores SIGINT, and Python
    then keeps ignoring it: `kill -INT` would not stop the session). Restored afterwards."""
    import signal

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    names = ("SIGTERM", "SIGHUP", "SIGINT")
    wanted = [getattr(signal, n) for n in names if hasattr(signal, n)]
    previous = {sig: signal.signal(sig, interrupt) for sig in wanted}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def signals_ignored() -> Iterator[None]:
    """While the recording is finalised a second Ctrl-C / SIGTERM / SIGHUP waits (SIGKILL still
    kills; the journal then stays for `gripstate live-recover`)."""
    import signal

    wanted = [getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)]
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in wanted}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def live(
    gripper: str = GripperOpt,
    taxels: str = typer.Option(
        ...,
        "--taxels",
        "-t",
        help="Taxel board serial device (/dev/ttyACM0), socket://HOST:PORT (a network bridge), "
        "another pyserial URL, or 'none' (all contacts 0).",
    ),
    estimator: str = typer.Option(
        "analytical",
        "--estimator",
        "-e",
        help="openloop, analytical[:THRESHOLD], pretrained (the shipped network) or a run folder.",
    ),
    record: Path | None = typer.Option(
        None,
        help="Also record the session as a gripstate dataset at this path (written as it goes "
        "to PATH.journal.jsonl, made into the dataset at the end).",
    ),
    overwrite: bool = typer.Option(
        False,
        help="Replace what an earlier `gripstate live` wrote at --record, --mcap or --out "
        "(anything else there is refused).",
    ),
    duration: float | None = typer.Option(
        None, callback=positive_float, help="Stop after this many seconds."
    ),
    rate: float = typer.Option(50.0, callback=positive_float, help="Loop rate, Hz."),
    out: Path | None = typer.Option(None, help="Write the JSON lines here instead of stdout."),
    object_name: str = typer.Option("unknown", "--object", help="Object name for the recording."),
    baud: int = typer.Option(115200, min=1, help="Taxel board baud rate."),
    io_timeout: float = TimeoutOpt,
    mcap: Path | None = typer.Option(
        None, help="Also write ROS 2 joint states and contacts to this .mcap file (docs/ros.md)."
    ),
    foxglove: int | None = typer.Option(
        None, help="Also serve them to Foxglove over WebSocket on this port (8765), loopback."
    ),
    foxglove_host: str = typer.Option("127.0.0.1", help="Interface of the Foxglove server."),
    urdf_limits: str = typer.Option(
        "raw", help="--mcap/--foxglove: 'raw' or 'clamp' angles beyond the URDF limits."
    ),
    mode_policy: str = typer.Option(
        "withhold",
        help="Outside the estimator's grasp modes (gMOD): withhold (q null, flagged), flag (q "
        "published, flagged) or stop (exit 2).",
    ),
    reconnect_timeout: float = typer.Option(
        30.0,
        callback=non_negative_float,
        help="Retry a lost gripper or taxel board this long, seconds (0: give up at once).",
    ),
    reconnect_max_delay: float = typer.Option(
        1.0,
        callback=positive_float,
        help="Longest wait between reconnection attempts (doubling from 0.05 s), seconds.",
    ),
) -> None:
    """Estimate joint angles live: gripper + taxels -> estimator -> JSON lines (50 Hz).

    A new grasp (estimator reset, taxels zeroed) starts when the hand is back fully open and
    nothing touches it, or at the next tick after SIGUSR1 (`kill -USR1 PID`, the PID is
    printed at start; POSIX only): that sample carries "reset": "SIGUSR1" and the recording
    lists the reset among its events.

    SIGTERM and SIGHUP stop it like Ctrl-C; the recording survives a SIGKILL up to the last
    second (recover it with `gripstate live-recover PATH.journal.jsonl`).
    """
    from gripstate.dataset.io import check_replaceable
    from gripstate.estimators import load_estimator
    from gripstate.estimators.base import check_sample_rate
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.hardware.live import GENERATOR as LIVE_GENERATOR
    from gripstate.hardware.live import (
        GraspSegmenter,
        JsonLinesSink,
        LiveConfig,
        LiveModeError,
        NoContacts,
        RobotiqSource,
        estimator_grasp_modes,
        live_provenance,
        run_live,
        signal_requests_reset,
    )
    from gripstate.hardware.recording import RecordingJournal, journal_path
    from gripstate.hardware.taxels import TaxelBoard, TaxelError

    hand = ROBOTIQ_3F
    summary = None
    with hardware_errors(), contextlib.ExitStack() as stack:
        config = LiveConfig(
            rate_hz=rate,
            duration_s=duration,
            object_name=object_name,
            mode_policy=mode_policy,
            reconnect_give_up_s=reconnect_timeout,
            reconnect_max_delay_s=max(reconnect_max_delay, 0.05),
        )
        from gripstate.ros.conventions import LIMIT_POLICIES

        if urdf_limits not in LIMIT_POLICIES:  # checked with or without --mcap/--foxglove
            raise ValueError(f"--urdf-limits {urdf_limits!r}: expected one of {LIMIT_POLICIES}")
        if record is not None and record.exists() and not overwrite:
            raise ValueError(f"{record}: already exists (pass --overwrite)")
        if out is not None:
            _check_lines_output(out, overwrite)
        if mcap is not None:  # before the journal and --out are opened: nothing left behind
            from gripstate.ros.mcap_out import check_mcap_output

            check_mcap_output(mcap, overwrite)
        if record is not None and journal_path(record).exists():
            raise ValueError(
                f"{journal_path(record)}: the journal of an unfinished recording is in the way; "
                f"turn it into a dataset with `gripstate live-recover {journal_path(record)}` "
                "or delete it"
            )
        est = load_estimator(estimator, hand)
        check_sample_rate(est, rate, "--rate")  # a network runs at the rate it was trained at
        if record is not None and overwrite:
            check_replaceable(record, LIVE_GENERATOR)  # now, not after the session
        modes = estimator_grasp_modes(est)
        grip = stack.enter_context(_open_gripper(gripper, io_timeout))
        grip.status()  # fail now, with a clear message, if it does not answer
        try:
            if taxels.lower() == "none":
                contacts = NoContacts(hand)
            else:
                contacts = stack.enter_context(TaxelBoard.open(taxels, hand, baudrate=baud))
        except TaxelError as e:
            raise ValueError(str(e)) from None
        stream = stack.enter_context(out.open("w", encoding="utf-8")) if out else sys.stdout
        sinks = [JsonLinesSink(stream)]
        journal = None
        if record is not None:
            prov = live_provenance(
                est,
                config,
                {"gripper": redact(gripper), "taxels": redact(taxels), "estimator": estimator},
            )
            prov["estimator_grasp_modes"] = list(modes)
            journal = RecordingJournal(
                record, hand, rate, prov, object_name=object_name, overwrite=overwrite
            )
            sinks.append(journal)
        if mcap is not None:
            from gripstate.ros.mcap_out import McapSink

            sinks.append(McapSink(mcap, hand, limit_policy=urdf_limits, overwrite=overwrite))
        if foxglove is not None:
            from gripstate.ros.foxglove_out import FoxgloveSink

            fox = FoxgloveSink(hand, foxglove, foxglove_host, limit_policy=urdf_limits)
            sinks.append(fox)
            console.print(f"Foxglove: ws://{foxglove_host}:{fox.port}", highlight=False)
        segmenter = GraspSegmenter(est.hand.motor_open + config.open_margin_counts)
        resettable = stack.enter_context(signal_requests_reset(segmenter))
        console.print(
            f"live: {redact(gripper)} + taxels {redact(taxels)} -> {est.name} "
            f"(grasp modes {', '.join(modes)}) at {rate:g} Hz"
            + (f", recording to {record}" if record else "")
            + "; Ctrl-C stops"
            + (f", `kill -USR1 {os.getpid()}` starts a new grasp" if resettable else ""),
            highlight=False,
        )

        def on_gap(gap) -> None:
            state = "reconnected" if gap.recovered else "not back"
            console.print(
                f"[yellow]{gap.device} lost: {gap.error}; {state} after {gap.duration_s:.2f} s, "
                f"{gap.missing} samples missing[/]",
                highlight=False,
            )

        try:
            with signals_as_interrupt():
                summary = run_live(
                    RobotiqSource(grip, hand),
                    contacts,
                    est,
                    config,
                    sinks=sinks,
                    on_gap=on_gap,
                    segmenter=segmenter,
                )
        except (TaxelError, LiveModeError) as e:
            raise ValueError(str(e)) from None
        finally:  # a lost gripper or taxel board ends the session: keep what was recorded
            with signals_ignored():
                for s in sinks:
                    s.close()
                if journal is not None:
                    done = journal.finalise()
                    if done is None:
                        console.print("[yellow]nothing recorded (no samples)[/]")
                    else:
                        console.print(
                            f"[green]recorded {done.samples} samples to {done.path}[/] "
                            f"({done.missing} missing in {done.gaps} gap(s))",
                            highlight=False,
                        )
        console.print(
            f"{summary.samples} samples, {summary.grasps} grasp(s) in {summary.elapsed_s:.1f} s"
            f" ({summary.missing} missing, {summary.late} late ticks, {summary.overruns} "
            f"overruns, {summary.mode_flagged} outside the grasp modes); {summary.timing()}"
            + (f" ({backend} stream)" if (backend := getattr(est, "stream_backend", None)) else ""),
            highlight=False,
        )


def live_recover(
    journal: Path = typer.Argument(..., help="The PATH.journal.jsonl of an interrupted session."),
    out: Path | None = typer.Option(
        None, help="Write the dataset here (default: where the session was recording to)."
    ),
    overwrite: bool = typer.Option(False, help="Replace an existing dataset there."),
) -> None:
    """Turn the journal of a killed `live --record` session into its dataset."""
    from gripstate.hardware.recording import finalise_journal

    with hardware_errors():
        done = finalise_journal(journal, out=out, overwrite=overwrite or None, recovered=True)
        if done is None:
            console.print(f"{journal}: no samples; journal removed", highlight=False)
            return
        console.print(
            f"[green]recovered {done.samples} samples to {done.path}[/] ({done.missing} missing"
            + (", a cut last line dropped" if done.dropped_partial_line else "")
            + ")",
            highlight=False,
        )


def register(app: typer.Typer) -> None:
    app.add_typer(gripper_app, name="gripper")
    app.command("live")(live)
    app.command("live-recover")(live_recover)
