"""Does a status read from the physics twin cost more at some phases of its control tick?

The twin (``gripstate gripper serve-sim --physics``) steps its physics every 4 ms control tick
in a thread of the same process as its Modbus server, and holds the interpreter for part of
each tick (the register sync, the truth line, the Python around ``mj_step``). ``gripstate
live`` reads at 50 Hz, five twin ticks per sample, so every read of one run lands at the same
phase of the twin's tick: a run whose reads meet that work waits for it at every tick, and a
run that misses it never does. This measures that directly: status reads
(``RobotiqGripper.positions_and_mode``, the live loop's read) at 50 Hz, ``--reads`` of them
at each of ``--offsets`` start offsets spread over one 4 ms tick (the twin's own clock origin
is not known here, so the offsets are relative to each other), the passes over all offsets
repeated ``--passes`` times, p50 / p90 / p99 per offset.

    python benchmarks/bench_twin_phase.py --json docs/results/twin_phase.json
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

import numpy as np
from _meta import run_meta, write_json
from bench_live_ticks import free_port, wait_port

from gripstate.hardware.robotiq import RobotiqGripper

TICK_S = 0.004  # the twin's control period
PERIOD_S = 0.02  # the live loop's 50 Hz


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offsets", type=int, default=8)
    ap.add_argument("--reads", type=int, default=150)
    ap.add_argument("--passes", type=int, default=2)
    ap.add_argument("--object", default="soda_can")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    meta = run_meta(("gripstate", "numpy", "mujoco", "pymodbus"))
    py = sys.executable
    gport, tport = free_port(), free_port()
    cli = [py, "-c", "from gripstate.cli import main; main()", "gripper", "serve-sim"]
    offsets = [k * TICK_S / args.offsets for k in range(args.offsets)]
    lat: dict[int, list[float]] = {k: [] for k in range(args.offsets)}
    with tempfile.TemporaryDirectory() as tmp:
        twin = subprocess.Popen(
            [*cli, "--physics", "--object", args.object, "--port", str(gport), "--taxels",
             f"tcp://127.0.0.1:{tport}", "--truth", f"{tmp}/truth.jsonl",
             "--activation-time", "0.05"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            wait_port(gport, 120.0)
            wait_port(tport, 120.0)
            gripper = RobotiqGripper.from_url(f"tcp://127.0.0.1:{gport}").connect()
            for _ in range(50):  # warm up
                gripper.positions_and_mode()
            for _ in range(args.passes):
                for k, off in enumerate(offsets):
                    now = time.monotonic()
                    t0 = now - (now % TICK_S) + off + PERIOD_S
                    for i in range(args.reads):
                        delay = t0 + i * PERIOD_S - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                        a = time.perf_counter()
                        gripper.positions_and_mode()
                        lat[k].append(time.perf_counter() - a)
            gripper.close()
        finally:
            twin.terminate()
            try:
                twin.wait(10)
            except subprocess.TimeoutExpired:
                twin.kill()
                twin.wait()
    rows = []
    for k, off in enumerate(offsets):
        ms = np.asarray(lat[k]) * 1e3
        p50, p90, p99 = (float(np.percentile(ms, p)) for p in (50, 90, 99))
        rows.append({"offset_ms": 1e3 * off, "reads": len(ms), "p50_ms": p50, "p90_ms": p90,
                     "p99_ms": p99})  # fmt: skip
        print(f"offset {1e3 * off:.2f} ms: p50 {p50:.3f}  p90 {p90:.3f}  p99 {p99:.3f} ms")
    p50s = [r["p50_ms"] for r in rows]
    print(f"p50 over the offsets: {min(p50s):.3f} to {max(p50s):.3f} ms")
    if args.json:
        write_json(args.json, meta, {"tick_s": TICK_S, "period_s": PERIOD_S,
                                     "object": args.object, "offsets": rows})  # fmt: skip


if __name__ == "__main__":
    main()
