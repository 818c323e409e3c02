"""Where the live tick's I/O time goes: one status read's round trip against four servers.

The live loop's tick (``benchmarks/bench_live_ticks.py``) spends most of its time in I/O: one
Modbus read of the gripper's 8 status registers per tick. Against the simulated gripper that
round trip includes the server's own time, which on the real gripper is the Robotiq's. This
benchmark separates the two, side by side in one run, polling each server the way the live
loop does (one request per 20 ms tick, so every request finds both processes idle):

* ``echo``: a plain TCP echo server (a Python socket loop), 12 bytes out and back: the
  operating system's and the interpreter's wake-up cost, the floor of any round trip;
* ``pymodbus``: a bare pymodbus asyncio TCP server with a plain register block, read with
  pymodbus's client: the library's floor, no gripstate code in the server;
* ``serve-sim``: ``gripstate gripper serve-sim`` (the kinematic register model), read with
  :class:`gripstate.hardware.robotiq.RobotiqGripper` (what ``gripstate live`` does);
* ``serve-sim --physics``: the physics twin (the MuJoCo grasp paced to the wall clock in the
  server process), the same client; the hand closes slowly onto an object meanwhile.

Each server runs in its own process; the servers are polled in turn, ``--rounds`` times, so
a drift of the machine touches all alike; quiet and beside a CPU-burning process. Prints
p50 / p99 in ms per server and condition, and each one's p50 over the bare pymodbus
server's. ``--json FILE`` writes them with the machine's load (``_meta``).

    python benchmarks/bench_modbus_floor.py [--seconds 5] [--rounds 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _meta import burning, run_meta, write_json
from bench_live_ticks import free_port, wait_port

from gripstate.hardware.robotiq import RobotiqGripper

ECHO = """
import socket, sys
srv = socket.create_server(("127.0.0.1", int(sys.argv[1])))
while True:
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    while (data := conn.recv(64)):
        conn.sendall(data)
    conn.close()
"""

PYMODBUS = """
import asyncio, sys, warnings
warnings.simplefilter("ignore")
from pymodbus.datastore import ModbusDeviceContext, ModbusSequentialDataBlock, ModbusServerContext
from pymodbus.server import StartAsyncTcpServer
block = ModbusSequentialDataBlock(1, [0] * 16)
ctx = ModbusServerContext(devices=ModbusDeviceContext(ir=block, hr=block), single=True)
asyncio.run(StartAsyncTcpServer(context=ctx, address=("127.0.0.1", int(sys.argv[1]))))
"""

SERVERS = ("echo", "pymodbus", "serve-sim", "serve-sim --physics")
PERIOD_S = 0.02  # the live loop's 50 Hz tick


def _start(name: str, port: int, tmp: str) -> subprocess.Popen:
    py = sys.executable
    cli = [py, "-c", "from gripstate.cli import main; main()", "gripper", "serve-sim",
           "--port", str(port), "--activation-time", "0.05"]  # fmt: skip
    argv = {
        "echo": [py, "-c", ECHO, str(port)],
        "pymodbus": [py, "-c", PYMODBUS, str(port)],
        "serve-sim": cli,
        "serve-sim --physics": [*cli, "--physics", "--object", "soda_can", "--truth",
                                f"{tmp}/truth.jsonl", "--overwrite"],
    }[name]  # fmt: skip
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _paced(fn, seconds: float) -> list[float]:
    """``fn()`` once per tick for ``seconds``; each call's wall time, s."""
    out = []
    start = time.monotonic()
    n = round(seconds / PERIOD_S)
    for i in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
        time.sleep(max(0.0, start + (i + 1) * PERIOD_S - time.monotonic()))
    return out[5:]  # the first requests set up the connection's state


class _Client:
    """One server's connection and its one-request call."""

    def __init__(self, name: str, port: int) -> None:
        self.name = name
        if name == "echo":
            self.sock = socket.create_connection(("127.0.0.1", port))
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.call = self._echo
        elif name == "pymodbus":
            from pymodbus.client import ModbusTcpClient

            self.client = ModbusTcpClient("127.0.0.1", port=port, timeout=1.0, retries=1)
            self.client.connect()
            self.call = lambda: self.client.read_input_registers(0, count=8, device_id=0)
        else:
            self.gripper = RobotiqGripper.from_url(f"tcp://127.0.0.1:{port}").connect()
            self.gripper.activate(timeout_s=30)
            self.gripper.move(0, wait=True, timeout_s=30)
            self.gripper.move(250, speed=0, force=50)  # closes slowly meanwhile
            self.call = self.gripper.status

    def _echo(self) -> None:
        self.sock.sendall(b"x" * 12)
        got = 0
        while got < 12:
            got += len(self.sock.recv(64))

    def close(self) -> None:
        for name in ("sock", "client", "gripper"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.close()


def measure(clients: list[_Client], seconds: float, rounds: int) -> dict[str, list[float]]:
    """Every client's per-request times (ms), the servers polled in turn ``rounds`` times."""
    times: dict[str, list[float]] = {c.name: [] for c in clients}
    for _ in range(rounds):
        for c in clients:
            times[c.name] += [1e3 * t for t in _paced(c.call, seconds)]
    return times


def summary(times: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    out = {}
    for name, t in times.items():
        a = np.asarray(t)
        out[name] = {"requests": int(a.size), "p50_ms": float(np.percentile(a, 50)),
                     "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}  # fmt: skip
    base = out["pymodbus"]["p50_ms"]
    for r in out.values():
        r["p50_over_pymodbus"] = r["p50_ms"] / base
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="per server, per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    meta = run_meta(("gripstate", "pymodbus", "mujoco"), seconds=args.seconds,
                    rounds=args.rounds, period_s=PERIOD_S)  # fmt: skip
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        ports = {name: free_port() for name in SERVERS}
        procs = [_start(name, ports[name], tmp) for name in SERVERS]
        clients: list[_Client] = []
        try:
            for name in SERVERS:
                wait_port(ports[name], 120.0)
                clients.append(_Client(name, ports[name]))
            for cond, n in (("quiet", 0), ("cpu_burner", 1)):
                with burning(n):
                    results[cond] = summary(measure(clients, args.seconds, args.rounds))
                print(f"{cond}:")
                for name, r in results[cond].items():
                    print(
                        f"  {name:20s} p50 {r['p50_ms']:.3f} ms  p99 {r['p99_ms']:.3f} ms  "
                        f"({r['p50_over_pymodbus']:.2f}x the bare pymodbus server's p50)"
                    )
        finally:
            for c in clients:
                c.close()
            for p in procs:
                p.terminate()
            for p in procs:
                p.wait(10)
    if args.json is not None:
        write_json(args.json, meta, {"results": results})


if __name__ == "__main__":
    main()
