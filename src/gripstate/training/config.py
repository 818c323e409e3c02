"""Training configs and the named presets (the seed paper's two networks and gripstate's own).

A :class:`RunConfig` is what ``gripstate train --model NAME`` resolves to and what a run
folder stores in ``config.json``: a name, a :class:`NetworkConfig` (architecture) and a
:class:`TrainConfig` (optimiser, epochs, validation, augmentation, speed knobs).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gripstate.config import config_from_dict
from gripstate.estimators.base import LEARNED_KINDS
from gripstate.estimators.networks.config import NetworkConfig

__all__ = ["TrainConfig", "RunConfig", "PRESETS", "preset", "load_config", "AUTO_THREADS"]

LOSSES = ("mse", "l1", "huber")
PRECISIONS = ("float32", "bfloat16")
DEVICES = ("auto", "cpu", "cuda")
AUTO_THREADS = 1  # train.threads = 0: one torch thread, robust to other load (see TrainConfig)
LENGTH_POOL_BATCHES = 16  # train.length_batches: batches per pool sorted by length


@dataclass(frozen=True)
class TrainConfig:
    """How to train (validated on creation).

    Attributes:
        epochs: passes over the training sequences.
        lr: Adam learning rate.
        weight_decay: Adam weight decay (L2, as ``torch.optim.Adam``).
        loss: ``"mse"``, ``"l1"`` or ``"huber"`` on the normalised targets (a network with
            ``uncertainty`` uses the Gaussian negative log-likelihood instead).
        batch_size: sequences per optimiser step; 0 = all of them (full batch, one step per
            epoch, the fast path on a CPU).
        buckets: full batch only: the sequences are sorted by length and cut into this many
            groups, each padded only to its own longest sequence; the gradient is still the
            exact full-batch gradient. 0 = choose automatically.
        length_batches: minibatches only (``batch_size`` > 0): each epoch the shuffled
            sequences are taken in pools of :data:`LENGTH_POOL_BATCHES` batches, sorted by
            length inside a pool and cut into batches, and the batches' order is shuffled, so
            a batch is padded only to lengths like its own members' (on data that mixes
            ~200-sample closing grasps with ~1,100-sample grasp cycles, most batches then
            need no cycle's length). Each batch's loss stays the mean over its own targets, so
            grouped batches weigh a short sequence's samples more than a long one's (about
            their length ratio). Off: uniformly random batches, padded to their longest.
        val_fraction: share of the training grasps held out for validation (whole grasps);
            the best checkpoint by validation error is kept. 0 = no validation.
        eval_every: epochs between validations.
        checkpoint_every: epochs between resumable checkpoints.
        lr_final_fraction: cosine decay of the learning rate to this fraction of ``lr`` at the
            last epoch; 1.0 = constant (the paper).
        grad_clip: clip the gradient norm (0 = off).
        contact_noise: std of Gaussian noise added to contact inputs during training.
        sensor_dropout: probability that a contact sensor of a training sequence reads 0 for
            the whole sequence (a dead sensor), per epoch.
        seed: seeds weights, validation split and augmentation.
        device: ``"auto"`` (a GPU when present), ``"cpu"`` or ``"cuda"``.
        threads: torch CPU threads; 0 = automatic, :data:`AUTO_THREADS` (one). Two threads
            on a two-core machine where any other process runs wait on each other at every
            time step (OpenMP barriers), so two threads collapse beside other jobs while one
            barely slows down (measured by ``benchmarks/bench_train_threads.py``, see
            docs/networks.md). ``--threads N`` overrides.
        std_inflation: fine-tuning without validation grasps keeps the initial network's
            calibrated std, times this factor (a network fitted to a few grasps is surer of
            itself than its errors on the next grasps warrant); 1 = as calibrated. The
            ``finetune`` preset's is fitted on development data (``fewshot.py --choose-std``).
        precision: ``"float32"``, or ``"bfloat16"``: the training forward and backward run
            under bfloat16 autocast (weights, optimiser and inference stay float32); faster for
            the equal-finger network on a CPU with AVX-512 BF16 / AMX (measured by
            ``benchmarks/bench_training.py``; its numbers are in README's benchmarks table).
    """

    epochs: int = 1000
    lr: float = 1e-3
    weight_decay: float = 0.0
    loss: str = "mse"
    batch_size: int = 0
    buckets: int = 0
    length_batches: bool = False
    val_fraction: float = 0.15
    eval_every: int = 10
    checkpoint_every: int = 50
    lr_final_fraction: float = 1.0
    grad_clip: float = 0.0
    contact_noise: float = 0.0
    sensor_dropout: float = 0.0
    seed: int = 0
    device: str = "auto"
    threads: int = 0
    precision: str = "float32"
    std_inflation: float = 1.0

    def __post_init__(self) -> None:
        def positive_int(name: str, allow_zero: bool = False) -> None:
            v = getattr(self, name)
            ok = (
                isinstance(v, int)
                and not isinstance(v, bool)
                and (v >= 0 if allow_zero else v >= 1)
            )
            if not ok:
                what = "a non-negative" if allow_zero else "a positive"
                raise ValueError(f"train.{name}: expected {what} integer, got {v!r}")

        positive_int("epochs")
        positive_int("eval_every")
        positive_int("checkpoint_every")
        for name in ("batch_size", "buckets", "threads", "seed"):
            positive_int(name, allow_zero=True)
        if not isinstance(self.length_batches, bool):
            raise ValueError(
                f"train.length_batches: expected true or false, got {self.length_batches!r}"
            )
        if not self.lr > 0:
            raise ValueError(f"train.lr: expected a positive learning rate, got {self.lr}")
        if not self.std_inflation > 0:
            raise ValueError(
                f"train.std_inflation: expected a positive factor, got {self.std_inflation}"
            )
        for name in ("weight_decay", "grad_clip", "contact_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"train.{name}: expected >= 0, got {getattr(self, name)}")
        if self.loss not in LOSSES:
            raise ValueError(f"train.loss: expected one of {LOSSES}, got {self.loss!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"train.val_fraction: expected [0, 1), got {self.val_fraction}")
        if not 0.0 <= self.sensor_dropout < 1.0:
            raise ValueError(f"train.sensor_dropout: expected [0, 1), got {self.sensor_dropout}")
        if not 0.0 < self.lr_final_fraction <= 1.0:
            raise ValueError(
                f"train.lr_final_fraction: expected (0, 1], got {self.lr_final_fraction}"
            )
        if self.precision not in PRECISIONS:
            raise ValueError(
                f"train.precision: expected one of {PRECISIONS}, got {self.precision!r}"
            )
        if self.device not in DEVICES:
            raise ValueError(f"train.device: expected one of {DEVICES}, got {self.device!r}")


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a training run: a name, the network and the training.

    ``kind`` is the network's role in the seed paper's findings, recorded in the run folder
    and read by the evaluation (never guessed from the name): ``"equal-finger"`` and
    ``"entire-hand"`` for the paper's two networks (and variants of them, e.g. tuned or GRU),
    ``"learned"`` for any other trained model.
    """

    name: str
    network: NetworkConfig = field(default_factory=NetworkConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    kind: str = "learned"

    def __post_init__(self) -> None:
        if not self.name or not all(ch.isalnum() or ch in "-_." for ch in self.name):
            raise ValueError(f"run name {self.name!r}: use letters, digits, '-', '_' or '.'")
        if self.kind not in LEARNED_KINDS:
            raise ValueError(f"kind: expected one of {sorted(LEARNED_KINDS)}, got {self.kind!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "network": self.network.to_dict(),
            "train": asdict(self.train),
        }

    @classmethod
    def from_dict(cls, d: Any, source: str = "run config") -> RunConfig:
        if not isinstance(d, dict):
            raise ValueError(f"{source}: expected a JSON object")
        unknown = sorted(set(d) - {"name", "kind", "network", "train"})
        if unknown:
            raise ValueError(f"{source}: unknown field(s) {unknown}")
        kind = d.get("kind", "learned")
        if kind not in LEARNED_KINDS:
            raise ValueError(
                f"{source}: field 'kind': expected one of {sorted(LEARNED_KINDS)}, got {kind!r}"
            )
        return cls(
            name=str(d.get("name", "custom")),
            kind=str(kind),
            network=NetworkConfig.from_dict(d.get("network", {}), f"{source}: field 'network'"),
            train=config_from_dict(TrainConfig, d.get("train", {}), f"{source}: field 'train'"),
        )

    def replace(self, epochs: int | None = None, **train: Any) -> RunConfig:
        """A copy with training fields replaced (``epochs`` and any :class:`TrainConfig`
        field)."""
        if epochs is not None:
            train["epochs"] = epochs
        return dataclasses.replace(self, train=dataclasses.replace(self.train, **train))


def _paper(layout: str, cell: str) -> RunConfig:
    # Seed paper, section IV-B: equal finger = one LSTM layer of 148 units, Adam lr 0.002,
    # weight decay 1e-5; entire hand = LSTM 37 units, Linear 184 + ReLU, lr 0.0009, wd 2e-5;
    # 1000 epochs each. Inputs: motor position and contact readings.
    if layout == "finger":
        net = NetworkConfig(layout="finger", cell=cell, hidden=148, head=())
        tr = TrainConfig(epochs=1000, lr=0.002, weight_decay=1e-5)
        name = "equal-finger"
    else:
        net = NetworkConfig(layout="hand", cell=cell, hidden=37, head=(184,))
        tr = TrainConfig(epochs=1000, lr=0.0009, weight_decay=2e-5)
        name = "entire-hand"
    return RunConfig(
        name=name if cell == "lstm" else f"{name}-gru", network=net, train=tr, kind=name
    )


def _gripstate() -> RunConfig:
    # gripstate's own design (docs/networks.md, with the measurements behind each choice):
    # one LSTM shared by all fingers like the equal-finger network (three times the data per
    # weight), but each finger's input also carries the whole hand's features and a one-hot
    # finger id, so every finger still sees the others like the entire-hand network; inputs
    # add the motor velocity dg and each sensor's running maximum (contact history); trained
    # in minibatches of 32 finger sequences (many more optimiser steps per epoch than one full
    # batch) with a cosine learning-rate decay, for 300 epochs; an ensemble of 4 such networks
    # (different initial weights, averaged) against the variance of learning from 48 grasps;
    # regularised with weight decay 1e-4, contact noise (0.03) and dead sensors (5 %).
    net = NetworkConfig(
        layout="shared",
        cell="lstm",
        hidden=48,
        layers=1,
        head=(64,),
        features=("g", "c", "dg", "cmax"),
        residual=None,
        uncertainty=False,
        ensemble=4,
    )
    tr = TrainConfig(
        epochs=300,
        lr=0.003,
        weight_decay=1e-4,
        loss="mse",
        batch_size=32,
        lr_final_fraction=0.05,
        grad_clip=1.0,
        contact_noise=0.03,
        sensor_dropout=0.05,
    )
    return RunConfig(name="gripstate", network=net, train=tr)


PRESETS: dict[str, RunConfig] = {
    "equal-finger": _paper("finger", "lstm"),
    "entire-hand": _paper("hand", "lstm"),
    "equal-finger-gru": _paper("finger", "gru"),
    "entire-hand-gru": _paper("hand", "gru"),
    "gripstate": _gripstate(),
}
PAPER_MODELS = ("equal-finger", "entire-hand")


def preset(name: str, epochs: int | None = None, **train: Any) -> RunConfig:
    """The named preset, optionally with fewer epochs or other training fields.

    >>> preset("entire-hand", epochs=200).train.epochs
    200
    """
    if name not in PRESETS:
        raise ValueError(f"unknown model {name!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[name].replace(epochs=epochs, **train)


def load_config(path: str | Path) -> RunConfig:
    """A :class:`RunConfig` from a JSON file (``{"name", "network", "train"}``, or a run
    folder's ``config.json``, or a tune folder's ``best.json``)."""
    path = Path(path)
    if path.is_dir():
        path = path / "config.json"
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such config file") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
    if isinstance(d, dict) and "config" in d and "network" not in d:
        d = d["config"]  # best.json of a tune folder
    if isinstance(d, dict) and d.get("format") == "gripstate-run":  # a run's config.json
        resolved = (d.get("training") or {}).get("config")
        if not isinstance(resolved, dict):
            raise ValueError(f"{path}: field 'training.config' missing; not a trained run?")
        d = resolved
    return RunConfig.from_dict(d, source=str(path))


def _pretrained(residual: str | None) -> RunConfig:
    # The network shipped as "pretrained" (benchmarks/pretrain.py, docs/networks.md): the
    # gripstate layout (one LSTM shared by the fingers, the hand as context) reading the
    # analytical estimate as an input; with residual="analytical" it predicts a correction of
    # that estimate (the physics as a prior, issue 9 item 6); a variance head and an ensemble
    # of 2 give the per-joint std (calibrated on validation grasps afterwards). Trained on a
    # domain-randomised corpus of thousands of grasps (closing grasps and whole cycles), so
    # far fewer epochs than on 48 grasps; minibatches grouped by length, so a closing grasp is
    # not padded to a cycle's length; sizes kept small enough to train in minutes on 2 cores.
    net = NetworkConfig(
        layout="shared",
        cell="lstm",
        hidden=48,
        layers=1,
        head=(64,),
        features=("g", "c", "dg", "cmax", "analytical"),
        residual=residual,
        uncertainty=True,
        ensemble=2,
    )
    tr = TrainConfig(
        epochs=20,
        lr=0.003,
        weight_decay=1e-5,
        batch_size=64,
        length_batches=True,  # the corpus mixes closing grasps and 5x longer cycles
        val_fraction=0.1,
        eval_every=1,
        checkpoint_every=1,
        lr_final_fraction=0.05,
        grad_clip=1.0,
        contact_noise=0.02,
        sensor_dropout=0.03,
    )
    return RunConfig(name="pretrained" if residual else "pretrained-plain", network=net, train=tr)


def _finetune() -> RunConfig:
    # Fine-tuning a pretrained network on a few labelled grasps (gripstate train --init):
    # the network comes from the initial run; this is the schedule. Its learning rate and
    # epochs were chosen on validation data by `python benchmarks/fewshot.py --choose
    # out/default --choose-dev ...` (the default world and the three development worlds,
    # never a held-out one; k = 3 and 12 labelled grasps, lr 3e-4 / 1e-3 / 3e-3, scored every
    # 10 epochs on the other grasps of the default experiment's training split, its test
    # grasps never used, and of each development world; the default world alone picks the
    # same: benchmarks/results/fewshot_choose.json, which a test holds this preset to). No
    # validation split: with 3..48 grasps a held-back grasp is worth more as training data, so
    # the number of epochs is fixed, and the std keeps the initial network's calibration,
    # widened by std_inflation.
    return RunConfig(
        name="finetuned",
        network=_pretrained(None).network,  # the shipped network (pretrained-plain)
        train=TrainConfig(
            epochs=40,
            lr=0.0003,
            weight_decay=1e-5,
            batch_size=8,
            val_fraction=0.0,
            eval_every=5,
            checkpoint_every=20,
            lr_final_fraction=0.1,
            grad_clip=1.0,
            contact_noise=0.02,
            sensor_dropout=0.03,
            # fitted with this schedule on the same development data (`fewshot.py
            # --choose-std`; fewshot_choose.json, which a test holds this to): fine-tuned on 3
            # or 12 grasps, the kept std's intervals covered too little there
            std_inflation=1.429,
        ),
    )


PRESETS["pretrained"] = _pretrained("analytical")
PRESETS["pretrained-plain"] = _pretrained(None)
PRESETS["finetune"] = _finetune()
