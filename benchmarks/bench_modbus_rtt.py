"""Where the live loop's gripper I/O time goes: a status read and its parts, one after another.

The live tick against the simulated gripper or the physics twin spends most of its time in one
Modbus status read (``RobotiqGripper.status()``, the pymodbus client, over loopback, to the
pymodbus server of ``gripstate gripper serve-sim``). This measures, in one run, at the live
loop's spacing (one request per ``--period`` ms, so each one wakes idle processes as a tick does):

* ``socket_echo``: a 12-byte echo over loopback to a plain asyncio server in another process:
  what the machine's wake-ups and loopback cost before any Modbus;
* ``bare_pymodbus``: pymodbus's client reading 8 input registers from a bare pymodbus asyncio
  server (a plain register block, no gripstate code) in another process: the library's own
  round trip, the floor under any register model served with it;
* ``status``: ``RobotiqGripper.status()`` against ``serve-sim`` (kinematic) in another process,
  the live loop's read;
* ``status_in_process``, ``server_handling``, ``server_send``: the same read against a server
  in a thread of this process, and inside that server the time from pymodbus's
  ``callback_data`` (the request's first bytes in) to the start of its response ``send``, and
  the send itself (pymodbus's framing and our register model). What is left of
  ``status_in_process`` is the client's encode/decode and the wake-ups.

The three parts run one after another in one process (not interleaved), so they compare as
medians of the same machine minutes apart; a p99 of a part is not a part of a p99.

Prints p50 / p99 in ms; ``--json FILE`` writes them with the machine's state
(``benchmarks/_meta.py``).

    python benchmarks/bench_modbus_rtt.py [--requests 500] [--period 20] [--json FILE]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
from _meta import run_meta, write_json
from bench_live_ticks import free_port, wait_port

ECHO = textwrap.dedent(
    """
    import asyncio, sys
    async def handle(r, w):
        while data := await r.read(64):
            w.write(data)
    async def main():
        srv = await asyncio.start_server(handle, "127.0.0.1", int(sys.argv[1]))
        await srv.serve_forever()
    asyncio.run(main())
    """
)


BARE_PYMODBUS = textwrap.dedent(
    """
    import asyncio, sys, warnings
    warnings.simplefilter("ignore")
    from pymodbus.datastore import (
        ModbusDeviceContext, ModbusSequentialDataBlock, ModbusServerContext)
    from pymodbus.server import StartAsyncTcpServer
    block = ModbusSequentialDataBlock(1, [0] * 16)
    ctx = ModbusServerContext(devices=ModbusDeviceContext(ir=block, hr=block), single=True)
    asyncio.run(StartAsyncTcpServer(context=ctx, address=("127.0.0.1", int(sys.argv[1]))))
    """
)


def _stats(seconds: list[float], skip: int) -> dict[str, float]:
    a = np.asarray(seconds[skip:]) * 1e3
    return {
        "p50_ms": round(float(np.percentile(a, 50)), 4),
        "p99_ms": round(float(np.percentile(a, 99)), 4),
        "n": int(a.size),
    }


def _paced(fn, n: int, period_s: float) -> list[float]:  # noqa: ANN001 - a callable
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
        time.sleep(max(0.0, period_s - (time.perf_counter() - t)))
    return out


def socket_echo(n: int, period_s: float) -> list[float]:
    import socket

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", ECHO, str(port)])
    try:
        wait_port(port)
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

            def once() -> None:
                s.sendall(b"x" * 12)
                s.recv(64)

            return _paced(once, n, period_s)
    finally:
        proc.kill()
        proc.wait()


def bare_pymodbus(n: int, period_s: float) -> list[float]:
    from pymodbus.client import ModbusTcpClient

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", BARE_PYMODBUS, str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        wait_port(port)
        client = ModbusTcpClient("127.0.0.1", port=port, timeout=1.0, retries=1)
        client.connect()
        try:
            return _paced(lambda: client.read_input_registers(0, count=8, device_id=0), n,
                          period_s)  # fmt: skip
        finally:
            client.close()
    finally:
        proc.kill()
        proc.wait()


def status_read(n: int, period_s: float) -> list[float]:
    from gripstate.hardware.robotiq import RobotiqGripper

    port = free_port()
    cmd = [sys.executable, "-m", "gripstate", "gripper", "serve-sim", "--port", str(port)]
    with tempfile.TemporaryDirectory() as cwd:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=cwd)
        try:
            wait_port(port)
            with RobotiqGripper.from_url(f"tcp://127.0.0.1:{port}") as g:
                return _paced(g.status, n, period_s)
        finally:
            proc.kill()
            proc.wait()


def server_handling(n: int, period_s: float) -> tuple[list[float], list[float], list[float]]:
    """(the client's status read, request in -> send start, send) per request, against a
    server in this process, timed inside pymodbus's request handler."""
    from pymodbus.server import requesthandler as rh

    from gripstate.hardware.robotiq import RobotiqGripper
    from gripstate.hardware.simulated import SimulatedGripper, SimulatedGripperServer

    handler = rh.ServerRequestHandler
    callback, send = handler.callback_data, handler.server_send
    first: list[float] = []  # the first bytes of the request being answered
    handling: list[float] = []
    sending: list[float] = []

    def timed_callback(self, data, addr=None):  # noqa: ANN001, ANN202 - pymodbus's signature
        if not first:
            first.append(time.perf_counter())
        return callback(self, data, addr)

    def timed_send(self, pdu, addr):  # noqa: ANN001, ANN202
        t = time.perf_counter()
        out = send(self, pdu, addr)
        handling.append(t - first.pop())
        sending.append(time.perf_counter() - t)
        return out

    handler.callback_data, handler.server_send = timed_callback, timed_send
    try:
        with SimulatedGripperServer(SimulatedGripper(), port=0) as server:
            with RobotiqGripper.from_url(f"tcp://127.0.0.1:{server.port}") as g:
                total = _paced(g.status, n, period_s)
    finally:
        handler.callback_data, handler.server_send = callback, send
    return total, handling, sending


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=500)
    ap.add_argument("--period", type=float, default=20.0, help="ms between requests")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    meta = run_meta(("gripstate", "numpy", "pymodbus"), requests=a.requests, period_ms=a.period)
    n, period, skip = a.requests, a.period / 1000.0, max(1, a.requests // 10)
    echo = _stats(socket_echo(n, period), skip)
    bare = _stats(bare_pymodbus(n, period), skip)
    status = _stats(status_read(n, period), skip)
    total, handling, sending = server_handling(n, period)
    results = {
        "socket_echo": echo,
        "bare_pymodbus": bare,
        "status": status,
        "status_in_process": _stats(total, skip),
        "server_handling": _stats(handling, skip),
        "server_send": _stats(sending, skip),
    }
    for name, r in results.items():
        print(f"{name:16s} p50 {r['p50_ms']:.3f} ms  p99 {r['p99_ms']:.3f} ms  ({r['n']})")
    if a.json:
        write_json(a.json, meta, results)


if __name__ == "__main__":
    main()
