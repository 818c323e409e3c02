"""Minibatches grouped by length against random minibatches, on a corpus that mixes lengths.

The ``pretrained`` preset trains on closing grasps (~200 samples) and whole grasp cycles
(~1,100): a random minibatch of 64 nearly always holds a cycle, so every batch runs the
recurrent pass over a cycle's length. ``train.length_batches`` sorts each pool of 16 batches by
length first (:func:`gripstate.training.loop.minibatches`). This times one training epoch of
the preset's network each way, alternating A, B, A, B on the same tensors so that both see the
same machine, quiet and then beside a CPU-burning process on the other core, and prints the
ratio of the medians, with the padded samples each way (the recurrent steps the epoch runs,
summed over batches).

Run: python benchmarks/bench_length_batches.py CORPUS [CORPUS ...] [--grasps N] [--repeats 3]
         [--json benchmarks/results/length_batches.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from _corpus import join_corpora
from _meta import burning, run_meta, write_json

from gripstate.dataset.io import Dataset
from gripstate.dataset.schema import GRASP
from gripstate.training import preset
from gripstate.training.loop import _epoch, make_augment, minibatches
from gripstate.training.train import prepare


def joined(folders: list[Path], n: int | None, seed: int = 0) -> Dataset:
    """The folders' grasps joined as pretrain.py joins them, ``n`` of them at random."""
    ds, _ = join_corpora(folders)
    if n is not None and n < len(ds.grasp_ids):
        keep = set(np.random.default_rng(seed).choice(sorted(ds.grasp_ids), n, replace=False))
        ds = Dataset(ds.frame[ds.frame[GRASP].isin(keep)], ds.metadata, ds.source)
    return ds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus", type=Path, nargs="+")
    ap.add_argument("--grasps", type=int, default=None, help="a random subset of this size")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    meta = run_meta(("gripstate", "torch"), repeats=args.repeats, torch_threads=1)
    ds = joined(args.corpus, args.grasps)
    base = preset("pretrained", threads=1).replace(val_fraction=0.0)
    est, fit_t, _, _ = prepare(ds, base, sorted(ds.grasp_ids), torch.device("cpu"))
    n = est.norm
    aug = make_augment(n.x_names, n.x_mean, n.x_std, base.train, "cpu")
    opt = torch.optim.Adam(est.model.parameters(), lr=base.train.lr)
    cfgs = {
        "random": dataclasses.replace(base.train, length_batches=False),
        "by_length": dataclasses.replace(base.train, length_batches=True),
    }
    padded = {}
    for name, cfg in cfgs.items():
        bs = minibatches(fit_t.eff, cfg, torch.Generator().manual_seed(0))
        padded[name] = int(sum(len(b) * int(fit_t.eff[b].max()) for b in bs))
    gen = torch.Generator().manual_seed(0)
    res = {
        "sequences": int(fit_t.x.shape[0]),
        "grasps": len(ds.grasp_ids),
        "batch_size": base.train.batch_size,
        "padded_samples": padded,
        "padded_ratio": padded["random"] / padded["by_length"],
    }
    for load in ("quiet", "burner"):  # the burner: a busy loop on the other core
        with burning(1 if load == "burner" else 0, settle_s=0.0):
            seconds: dict[str, list[float]] = {k: [] for k in cfgs}
            for r in range(args.repeats):
                for name, cfg in cfgs.items():
                    t = time.perf_counter()
                    _epoch(est.model, opt, fit_t, cfg, fit_t.n_targets, aug, gen)
                    seconds[name].append(time.perf_counter() - t)
                    print(f"{load}, repeat {r + 1}: {name} {seconds[name][-1]:.1f} s", flush=True)
        med = {k: statistics.median(v) for k, v in seconds.items()}
        res[load] = {
            "epoch_seconds": seconds,
            "median_seconds": med,
            "speedup": med["random"] / med["by_length"],
        }
        print(
            f"{load}: {res['sequences']} sequences of {res['grasps']} grasps: one epoch random "
            f"{med['random']:.1f} s, by length {med['by_length']:.1f} s "
            f"({res[load]['speedup']:.2f}x; padded samples {res['padded_ratio']:.2f}x fewer)"
        )
    if args.json:
        write_json(args.json, meta, res)


if __name__ == "__main__":
    main()
