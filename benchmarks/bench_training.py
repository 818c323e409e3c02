"""Training speed of the paper's two networks: gripstate's loop against a plain padded loop.

For each paper network (entire hand, equal finger) on one dataset, on a fixed number of CPU
threads (default 2), this measures in one run:

* ``gripstate``: :func:`gripstate.training.loop.fit` as ``gripstate train`` runs it (full batch,
  sequences cut after their last ground truth, length buckets, validation every 10 epochs);
* ``plain``: the textbook full-batch loop: every sequence padded to the longest, one
  ``nn.LSTM`` call, masked MSE, one Adam step per epoch (same data, same network);
* ``packed`` (with ``--packed``): the plain loop with ``pack_padded_sequence``.

and prints the wall time of ``--epochs`` epochs (default 1000, the paper's), the ratio, and the
achieved GFLOP/s of the recurrent arithmetic (forward + backward ~ 3 x the forward matmul
FLOPs over the time steps actually computed) beside the GFLOP/s of a large float32 matmul and of
a matmul of the recurrent step's own shape, measured on this machine in the same run.
Loops other than gripstate's are timed over ``--baseline-epochs`` and scaled (every full-batch
epoch costs the same).

    python benchmarks/bench_training.py /tmp/sim-default            # the goal: 2 threads
    python benchmarks/bench_training.py DATA --epochs 100 --packed  # quicker look
    python benchmarks/bench_training.py DATA --precision bfloat16   # gripstate's loop in bf16
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from _meta import run_meta, write_json

from gripstate.dataset import load_dataset, split_grasps
from gripstate.training import preset
from gripstate.training.loop import FitState, fit, masked_loss
from gripstate.training.train import prepare

GOALS_S = {"entire-hand": 40.0, "equal-finger": 240.0}  # wall seconds for GOAL_EPOCHS
GOAL_EPOCHS = 1000


def recurrent_flops(cfg, n_in: int, steps: int) -> float:
    """Forward + backward FLOPs of the recurrent layers over ``steps`` sequence-steps."""
    H, gates = cfg.hidden, 4 if cfg.cell == "lstm" else 3
    per = 0.0
    for layer in range(cfg.layers):
        i = n_in if layer == 0 else H
        per += 2.0 * gates * H * (i + H)
    return 3.0 * per * steps


def matmul_gflops(m: int, k: int, n: int, seconds: float = 1.0) -> float:
    a, b = torch.randn(m, k), torch.randn(k, n)
    for _ in range(3):
        a @ b
    reps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a @ b
        reps += 1
    return 2.0 * m * k * n * reps / (time.perf_counter() - t0) / 1e9


def plain_loop(est, fit_t, cfg, epochs: int, packed: bool, T_pad: int) -> tuple[float, float]:
    """Seconds for ``epochs`` of the plain padded (or packed) loop; returns (s, steps/epoch)."""
    torch.manual_seed(0)
    model = type(est.model)(est.config, est.model.n_in, est.model.n_out)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    x, y, m = fit_t.x, fit_t.y, fit_t.m
    B, T = x.shape[:2]
    # The plain loop pads everything to the longest *recorded* sequence, not the cut length.
    if T_pad > T:
        pad = T_pad - T
        x = torch.cat([x, x[:, -1:].expand(B, pad, x.shape[2])], dim=1)
        y = torch.cat([y, torch.zeros(B, pad, y.shape[2])], dim=1)
        m = torch.cat([m, torch.zeros(B, pad, m.shape[2])], dim=1)
    lengths = torch.as_tensor(fit_t.eff)
    n = m.sum()
    t0 = time.perf_counter()
    for _ in range(epochs):
        opt.zero_grad()
        if packed:
            from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

            p = pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False)
            h, _ = model.rnn(p)
            h, _ = pad_packed_sequence(h, batch_first=True, total_length=T_pad)
            mean = model.out(model.head(h))
            if est.config.uncertainty:
                mean = mean[..., : est.model.n_out]
        else:
            mean, _, _ = model(x)
        loss = masked_loss(mean, None, y, m, "mse") / n
        loss.backward()
        opt.step()
    return time.perf_counter() - t0, float(B * T_pad)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", help="dataset folder (e.g. gripstate simulate --out DIR)")
    ap.add_argument("--epochs", type=int, default=1000)
    ap.add_argument("--baseline-epochs", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--models", default="entire-hand,equal-finger")
    ap.add_argument(
        "--packed",
        action="store_true",
        help="also time pack_padded_sequence (slow: about 25x the plain loop)",
    )
    ap.add_argument("--precision", default="float32", help="float32 or bfloat16 (autocast)")
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    meta = run_meta(("gripstate", "numpy", "torch"), threads=args.threads)
    ds = load_dataset(args.dataset)
    train_ids, _ = split_grasps(ds.grasp_ids, seed=0)
    big = matmul_gflops(1024, 1024, 1024)
    print(f"dataset {args.dataset}: {len(train_ids)} training grasps; torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")  # fmt: skip
    print(f"float32 matmul 1024^3: {big:.1f} GFLOP/s")
    results = {
        "threads": args.threads,
        "epochs": args.epochs,
        "goal_epochs": GOAL_EPOCHS,
        "baseline_epochs": args.baseline_epochs,
        "packed": args.packed,
        "precision": args.precision,
        "matmul_gflops": big,
        "models": {},
    }
    for name in args.models.split(","):
        cfg = preset(name, epochs=args.epochs, device="cpu", precision=args.precision)
        est, fit_t, val_t, split = prepare(ds, cfg, train_ids, torch.device("cpu"))
        T_pad = int(ds.batch(split["fit"]).lengths.max())
        B = fit_t.x.shape[0]
        step_gf = matmul_gflops(B, est.config.hidden, 4 * est.config.hidden, seconds=0.5)
        # gripstate's loop, exactly as `gripstate train` runs it.
        model = est.model
        opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr,
                               weight_decay=cfg.train.weight_decay)  # fmt: skip
        gen = torch.Generator().manual_seed(0)
        t0 = time.perf_counter()
        state = fit(model, opt, fit_t, val_t, cfg.train, FitState(), None, gen)
        ours = time.perf_counter() - t0
        steps_ours = sum(len(idx) * Tb for idx, Tb in fit_t.buckets)
        gf_ours = recurrent_flops(est.config, model.n_in, steps_ours) * args.epochs / ours / 1e9
        # The plain padded loop (and packed), timed over fewer epochs and scaled.
        plain_s, steps_plain = plain_loop(est, fit_t, cfg.train, args.baseline_epochs, False, T_pad)
        plain = plain_s * args.epochs / args.baseline_epochs
        gf_plain = (
            recurrent_flops(est.config, model.n_in, steps_plain)
            * args.baseline_epochs / plain_s / 1e9
        )  # fmt: skip
        row = {
            "sequences": B,
            "padded_length": T_pad,
            "cut_length": int(fit_t.x.shape[1]),
            "buckets": [[len(idx), Tb] for idx, Tb in fit_t.buckets],
            "seconds": ours,
            "plain_seconds": plain,
            "speedup": plain / ours,
            "gflops": gf_ours,
            "plain_gflops": gf_plain,
            "step_matmul_gflops": step_gf,
            "best_val_mae_rad": float(state.best_mae_rad),
            "goal_seconds": GOALS_S.get(name),
        }
        if args.packed:
            n_packed = max(2, args.baseline_epochs // 10)
            packed_s, _ = plain_loop(est, fit_t, cfg.train, n_packed, True, T_pad)
            row["packed_seconds"] = packed_s * args.epochs / n_packed
            row["packed_slowdown_vs_plain"] = row["packed_seconds"] / plain
        results["models"][name] = row
        print(f"\n{name}: {B} sequences, padded to {T_pad}, cut to "
              f"{row['cut_length']}, buckets (count, length) {row['buckets']}")  # fmt: skip
        print(f"  {args.epochs} epochs gripstate: {ours:7.1f} s   ({gf_ours:.1f} GFLOP/s "
              f"recurrent; best validation MAE {state.best_mae_rad:.4f} rad)")  # fmt: skip
        print(f"  {args.epochs} epochs plain    : {plain:7.1f} s   ({gf_plain:.1f} GFLOP/s; "
              f"scaled from {args.baseline_epochs} epochs)")  # fmt: skip
        H = est.config.hidden
        print(f"  speed-up {plain / ours:.2f}x; recurrent arithmetic at {gf_ours / big:.0%} of the "
              f"big matmul, {gf_ours / step_gf:.0%} of a ({B}x{H})@({H}x{4 * H}) matmul "
              f"({step_gf:.1f} GFLOP/s)")  # fmt: skip
        if args.packed:
            print(f"  packed (pack_padded_sequence): {row['packed_seconds']:7.1f} s, "
                  f"{row['packed_slowdown_vs_plain']:.1f}x slower than plain")  # fmt: skip
        if row["goal_seconds"]:
            at_goal = ours * GOAL_EPOCHS / args.epochs  # every full-batch epoch costs the same
            how = "" if args.epochs == GOAL_EPOCHS else f", about {at_goal:.0f} s extrapolated"
            ok = "meets" if at_goal < row["goal_seconds"] else "MISSES"
            print(f"  goal < {row['goal_seconds']:.0f} s at {GOAL_EPOCHS} epochs{how}: {ok}")
    if args.json:
        write_json(args.json, meta, results)


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
