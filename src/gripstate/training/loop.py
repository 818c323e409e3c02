"""The optimisation loop: masked loss, length buckets, augmentation, validation, checkpoints.

Shapes: B sequences, T samples, D_in inputs, O outputs (see
:mod:`gripstate.estimators.networks.model`). Everything here works on normalised tensors.

Speed (2 CPU cores, the paper's sizes): the default is one full-batch step per epoch, inputs
padded and the loss masked (packed sequences were 8-25x slower here). Sequences are sorted by
*effective* length, the sample after their last ground truth; because every network is causal,
the samples after it cannot change the loss, so they are cut off. The sorted sequences are cut
into a few length buckets, each padded only to its own longest member; the gradients of all
buckets are summed before the one optimiser step, which is exactly the full-batch gradient.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from gripstate.training.config import LENGTH_POOL_BATCHES, TrainConfig

__all__ = [
    "SplitTensors",
    "FitState",
    "fit",
    "masked_loss",
    "choose_buckets",
    "lr_at",
    "minibatches",
]


@dataclass
class SplitTensors:
    """One split (fit or validation) on the training device.

    Attributes:
        x: (B, T, D_in) normalised inputs.
        y: (B, T, O) normalised targets, 0 where missing.
        m: (B, T, O) 1.0 where a target exists.
        eff: (B,) effective lengths (last target + 1), numpy.
        y_std: (O,) rad per normalised unit (for errors in rad).
        buckets: ``(index tensor, T_b)`` per length bucket.
    """

    x: torch.Tensor
    y: torch.Tensor
    m: torch.Tensor
    eff: np.ndarray
    y_std: torch.Tensor
    buckets: list[tuple[torch.Tensor, int]] = field(default_factory=list)

    @property
    def n_targets(self) -> float:
        return float(self.m.sum().item())

    @classmethod
    def build(
        cls,
        x: np.ndarray,
        y: np.ndarray,
        y_std: np.ndarray,
        device: torch.device,
        n_buckets: int = 0,
    ) -> SplitTensors:
        """From normalised ``x (B, T, D_in)`` and ``y (B, T, O)`` (NaN = no target).

        Sequences without any target are dropped; each is cut at its effective length.
        """
        m = np.isfinite(y)
        has = m.any(axis=2)  # (B, T)
        keep = has.any(axis=1)
        x, y, m, has = x[keep], y[keep], m[keep], has[keep]
        T = x.shape[1]
        eff = T - np.argmax(has[:, ::-1], axis=1)  # last target + 1
        order = np.argsort(eff, kind="stable")
        x, y, m, eff = x[order], y[order], m[order], eff[order]
        T_eff = int(eff.max()) if len(eff) else 0
        out = cls(
            x=torch.as_tensor(x[:, :T_eff], dtype=torch.float32, device=device),
            y=torch.as_tensor(np.where(m, y, 0.0)[:, :T_eff], dtype=torch.float32, device=device),
            m=torch.as_tensor(m[:, :T_eff], dtype=torch.float32, device=device),
            eff=eff,
            y_std=torch.as_tensor(y_std, dtype=torch.float32, device=device),
        )
        out.buckets = choose_buckets(eff, n_buckets, device)
        return out


def choose_buckets(
    eff: np.ndarray, n_buckets: int, device: torch.device | str = "cpu"
) -> list[tuple[torch.Tensor, int]]:
    """Cut sequences sorted by effective length ``eff (B,)`` into contiguous groups.

    ``n_buckets=0`` picks the number (1..8) that minimises a cost model of the recurrent
    work, ``sum_b T_b * (B_b + 32)``: 32 stands for the fixed cost of one time step (a small
    batch does not run proportionally faster).
    """
    B = len(eff)
    if B == 0:
        return []

    def groups(k: int) -> list[np.ndarray]:
        return [g for g in np.array_split(np.arange(B), k) if len(g)]

    if n_buckets == 0:
        best, best_cost = 1, math.inf
        for k in range(1, min(8, B) + 1):
            cost = sum(int(eff[g[-1]]) * (len(g) + 32) for g in groups(k))
            if cost < best_cost * 0.97:  # more buckets only when clearly cheaper
                best, best_cost = k, cost
        n_buckets = best
    return [(torch.as_tensor(g, device=device), int(eff[g[-1]])) for g in groups(min(n_buckets, B))]


def masked_loss(
    mean: torch.Tensor,
    logvar: torch.Tensor | None,
    y: torch.Tensor,
    m: torch.Tensor,
    kind: str,
) -> torch.Tensor:
    """Sum of the per-element loss where ``m`` is 1 (missing targets give no gradient).

    Args:
        mean, y, m: (B, T, O). logvar: (B, T, O) or None.
        kind: ``"mse"``, ``"l1"`` or ``"huber"``; with ``logvar`` the Gaussian NLL.
    """
    keep = m > 0
    # where() before any arithmetic: a NaN target in a masked-out place must give neither a
    # NaN loss nor a NaN gradient (0 * NaN is NaN, so multiplying by the mask is not enough).
    err = torch.where(keep, mean - y, torch.zeros_like(mean))
    if logvar is not None:
        logvar = torch.where(keep, logvar, torch.zeros_like(logvar))
        per = 0.5 * (logvar + err.square() * torch.exp(-logvar))
    elif kind == "mse":
        per = err.square()
    elif kind == "l1":
        per = err.abs()
    else:
        a = err.abs()
        per = torch.where(a < 1.0, 0.5 * err.square(), a - 0.5)
    return torch.where(keep, per, torch.zeros_like(per)).sum()


def lr_at(epoch: int, cfg: TrainConfig) -> float:
    """Learning rate of ``epoch`` (0-based): cosine from ``lr`` to ``lr * lr_final_fraction``."""
    f = cfg.lr_final_fraction
    if f >= 1.0 or cfg.epochs <= 1:
        return cfg.lr
    return cfg.lr * (f + (1.0 - f) * 0.5 * (1.0 + math.cos(math.pi * epoch / (cfg.epochs - 1))))


@dataclass
class Augment:
    """Contact noise and dead sensors, applied to normalised inputs, per physical sensor.

    A sensor can appear in several channels of one row: its raw reading and running maximum,
    and, in the ``shared`` layout, both as the row's own finger's reading (``c1``) and in the
    whole-hand context (``A:c1``). Each physical sensor gets one noise value per sample and
    one dead/alive draw per sequence, applied to every channel that carries it, so an
    augmented input is one the hand could produce.

    Attributes:
        sensor: (D_in,) long, physical sensor id of each channel; for an own-finger channel
            (``own``) the sensor's index within the finger; -1 = not a contact channel.
        own: (D_in,) bool, channel of the row's own finger (its id comes from ``own_ids``).
        own_ids: (F, S) long, physical id of finger f's sensor s (empty without own channels).
        finger_channels: (F,) long, the ``is:F`` one-hot channels that say a row's finger.
        raw_channel: (D_in,) bool, True for the raw contact readings (noise goes there).
        zero: (D_in,) normalised value of a raw 0 reading.
        scale: (D_in,) normalised units per raw unit.
    """

    sensor: torch.Tensor
    own: torch.Tensor
    own_ids: torch.Tensor
    finger_channels: torch.Tensor
    raw_channel: torch.Tensor
    zero: torch.Tensor
    scale: torch.Tensor
    noise: float
    dropout: float

    @property
    def n_sensors(self) -> int:
        fixed = int(self.sensor[~self.own].max().item()) if bool((~self.own).any()) else -1
        owned = int(self.own_ids.max().item()) if self.own_ids.numel() else -1
        return max(fixed, owned) + 1

    @property
    def active(self) -> bool:
        return (self.noise > 0 or self.dropout > 0) and bool((self.sensor >= 0).any())

    def channel_sensors(self, x: torch.Tensor) -> torch.Tensor:
        """(B, D_in) long: the physical sensor of each channel of each row (-1: none)."""
        B = x.shape[0]
        ids = self.sensor.expand(B, -1)
        if not bool(self.own.any()):
            return ids
        raw_is = (x[:, 0, self.finger_channels] - self.zero[self.finger_channels]) / self.scale[
            self.finger_channels
        ]
        finger = raw_is.argmax(dim=1)  # (B,) the row's finger, from its one-hot channels
        local = torch.where(self.own, self.sensor, torch.zeros_like(self.sensor))
        own_ids = self.own_ids[finger][:, local]  # (B, D_in)
        return torch.where(self.own.expand(B, -1), own_ids, ids)

    def __call__(self, x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        B, T, _ = x.shape
        ids = self.channel_sensors(x)  # (B, D_in)
        has = ids >= 0
        idx = ids.clamp(min=0)
        n_sensors = self.n_sensors
        if self.noise > 0:
            n = torch.randn((B, T, n_sensors), generator=gen, device=x.device)  # raw units
            n_ch = torch.gather(n, 2, idx[:, None, :].expand(B, T, -1)) * (self.noise * self.scale)
            x = x + torch.where(self.raw_channel & has[:, None, :], n_ch, torch.zeros_like(n_ch))
        if self.dropout > 0:
            dead = torch.rand((B, n_sensors), generator=gen, device=x.device) < self.dropout
            dead_ch = torch.gather(dead, 1, idx) & has  # (B, D_in)
            x = torch.where(dead_ch[:, None, :], self.zero, x)
        return x


def make_augment(
    names: list[str], x_mean: np.ndarray, x_std: np.ndarray, cfg: TrainConfig, device
) -> Augment:
    """Augmentation from input channel names (``c1``, ``cmax1``, ``A:c1``, ``is:A`` ...).

    Unprefixed contact channels are the row's own finger's when ``is:F`` channels exist (the
    ``shared`` layout), else the one finger a row is (the ``finger`` layout).
    """
    fingers = [n.split(":", 1)[1] for n in names if n.startswith("is:")]
    keys: dict[str, int] = {}

    def contact(feat: str) -> str | None:
        if feat.startswith("cmax"):
            return feat[4:]
        if feat.startswith("c") and feat[1:].isalnum():
            return feat[1:]
        return None

    local: dict[str, int] = {}
    sensor, own, raw = [], [], []
    for n in names:
        prefix, _, feat = n.rpartition(":")
        s = contact(feat) if prefix != "is" else None
        if s is None:
            sensor.append(-1)
            own.append(False)
            raw.append(False)
            continue
        raw.append(not feat.startswith("cmax"))
        if prefix or not fingers:
            sensor.append(keys.setdefault(f"{prefix}:{s}", len(keys)))
            own.append(False)
        else:
            sensor.append(local.setdefault(s, len(local)))
            own.append(True)
    own_ids = [[keys.setdefault(f"{f}:{s}", len(keys)) for s in local] for f in fingers]
    t = lambda a, dt=torch.float32: torch.as_tensor(np.asarray(a), dtype=dt, device=device)  # noqa: E731
    finger_idx = [names.index(f"is:{f}") for f in fingers]
    return Augment(
        sensor=t(sensor, torch.long),
        own=t(own, torch.bool),
        own_ids=t(own_ids if local else np.zeros((0, 0)), torch.long),
        finger_channels=t(finger_idx if local else [], torch.long),
        raw_channel=t(raw, torch.bool),
        zero=t(-x_mean / x_std),
        scale=t(1.0 / x_std),
        noise=cfg.contact_noise,
        dropout=cfg.sensor_dropout,
    )


@dataclass
class FitState:
    """Everything a resumed run needs (besides model and optimiser tensors)."""

    epoch: int = 0  # epochs completed
    history: dict[str, list] = field(
        default_factory=lambda: {
            "epoch": [],
            "train_loss": [],
            "eval_epoch": [],
            "val_loss": [],
            "val_mae_rad": [],
        }
    )
    best_mae_rad: float = math.inf
    best_epoch: int = -1
    best_weights: dict[str, torch.Tensor] | None = None
    seconds: float = 0.0


def evaluate(model: torch.nn.Module, data: SplitTensors, kind: str) -> tuple[float, float]:
    """(mean loss per target, mean absolute error in rad) of ``data``."""
    was = model.training
    model.eval()
    loss, err, n = 0.0, 0.0, data.n_targets
    with torch.no_grad():
        for idx, Tb in data.buckets:
            mean, logvar, _ = model(data.x[idx, :Tb])
            y, m = data.y[idx, :Tb], data.m[idx, :Tb]
            loss += float(masked_loss(mean, logvar, y, m, kind))
            err += float(((mean - y).abs() * data.y_std * m).sum())
    model.train(was)
    return loss / max(n, 1.0), err / max(n, 1.0)


def bfloat16_supported(device: torch.device) -> bool:
    """Whether bfloat16 autocast can run the recurrent layers on ``device``: on a CPU, oneDNN
    needs AVX-512 BF16 or AMX (without them torch's LSTM fails inside oneDNN with "could not
    create a primitive descriptor"); other devices are left to torch."""
    if device.type != "cpu":
        return True
    probe = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    try:
        return bool(probe()) if probe is not None else True
    except RuntimeError:
        return True


def check_precision(cfg: TrainConfig, device: torch.device) -> None:
    """Raise ValueError (one line, naming the field) when ``cfg.precision`` cannot run here."""
    if cfg.precision == "bfloat16" and not bfloat16_supported(device):
        raise ValueError(
            "train.precision: bfloat16 needs a CPU with AVX-512 BF16 or AMX (oneDNN has no "
            "bfloat16 LSTM on this one); use float32"
        )


def fit(
    model: torch.nn.Module,
    opt: torch.optim.Optimizer,
    train: SplitTensors,
    val: SplitTensors | None,
    cfg: TrainConfig,
    state: FitState,
    augment: Augment | None,
    gen: torch.Generator,
    on_epoch: Callable[[int, float], None] | None = None,
    on_eval: Callable[[FitState], None] | None = None,
    on_checkpoint: Callable[[FitState], None] | None = None,
) -> FitState:
    """Train from ``state.epoch`` to ``cfg.epochs``; updates and returns ``state``.

    Validation (or, without a validation split, the training set) is evaluated every
    ``eval_every`` epochs and at the last; the best weights by MAE are kept in ``state``.
    ``on_eval`` may raise (e.g. to prune a tuning trial); ``on_checkpoint`` is called every
    ``checkpoint_every`` epochs, at the end, and on KeyboardInterrupt before it propagates.
    """
    import time

    check_precision(cfg, train.x.device)
    model.train()
    n_total = train.n_targets
    check = val if val is not None else train
    t_start = time.perf_counter() - state.seconds
    try:
        for epoch in range(state.epoch, cfg.epochs):
            for g in opt.param_groups:
                g["lr"] = lr_at(epoch, cfg)
            total = _epoch(model, opt, train, cfg, n_total, augment, gen)
            state.epoch = epoch + 1
            state.seconds = time.perf_counter() - t_start
            state.history["epoch"].append(epoch + 1)
            state.history["train_loss"].append(total)
            if on_epoch is not None:
                on_epoch(epoch + 1, total)
            last = epoch + 1 == cfg.epochs
            if (epoch + 1) % cfg.eval_every == 0 or last:
                vloss, vmae = evaluate(model, check, cfg.loss)
                state.history["eval_epoch"].append(epoch + 1)
                state.history["val_loss"].append(vloss)
                state.history["val_mae_rad"].append(vmae)
                if vmae < state.best_mae_rad:
                    state.best_mae_rad, state.best_epoch = vmae, epoch + 1
                    state.best_weights = {
                        k: v.detach().clone() for k, v in model.state_dict().items()
                    }
                if on_eval is not None:
                    on_eval(state)
            if on_checkpoint is not None and ((epoch + 1) % cfg.checkpoint_every == 0 or last):
                on_checkpoint(state)
    except KeyboardInterrupt:
        if on_checkpoint is not None:
            on_checkpoint(state)
        raise
    return state


def _epoch(
    model: torch.nn.Module,
    opt: torch.optim.Optimizer,
    data: SplitTensors,
    cfg: TrainConfig,
    n_total: float,
    augment: Augment | None,
    gen: torch.Generator,
) -> float:
    """One epoch; returns the mean training loss per target."""
    aug = augment if augment is not None and augment.active else None
    bf16 = cfg.precision == "bfloat16"

    def run(idx: torch.Tensor, Tb: int, norm: float) -> float:
        x = data.x[idx, :Tb]
        if aug is not None:
            x = aug(x, gen)
        with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=bf16):
            mean, logvar, _ = model.forward_members(x)  # (K, B, T, O): each its own loss
        mean = mean.float()
        logvar = None if logvar is None else logvar.float()
        K = mean.shape[0]
        loss = masked_loss(mean, logvar, data.y[idx, :Tb], data.m[idx, :Tb], cfg.loss) / (norm * K)
        loss.backward()
        return float(loss.detach())

    def step() -> None:
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()

    if cfg.batch_size == 0:  # exact full-batch gradient, summed over length buckets
        opt.zero_grad(set_to_none=True)
        total = sum(run(idx, Tb, n_total) for idx, Tb in data.buckets)
        step()
        return total
    total = 0.0
    for idx in minibatches(data.eff, cfg, gen):
        Tb = int(data.eff[idx].max())
        idx_t = torch.as_tensor(idx, device=data.x.device)
        n = float(data.m[idx_t, :Tb].sum())
        if n == 0:
            continue
        opt.zero_grad(set_to_none=True)
        total += run(idx_t, Tb, n) * n / n_total
        step()
    return total


def minibatches(eff: np.ndarray, cfg: TrainConfig, gen: torch.Generator) -> list[np.ndarray]:
    """One epoch's minibatches: sorted index arrays into the ``(B,)`` sequences.

    ``eff (B,)`` samples: each sequence's length (up to its last observed target). Plain: a
    seeded permutation cut into ``cfg.batch_size`` chunks. With ``cfg.length_batches``: the
    permutation is cut into pools of ``LENGTH_POOL_BATCHES * batch_size``, each pool is
    sorted by length (stable, so ties keep the permutation's order) and cut into batches,
    and the batches are put in a second seeded random order. Every sequence is in exactly
    one batch either way.
    """
    B, bs = len(eff), cfg.batch_size
    perm = torch.randperm(B, generator=gen, device="cpu").numpy()
    if not cfg.length_batches:
        return [np.sort(perm[s : s + bs]) for s in range(0, B, bs)]
    pool = LENGTH_POOL_BATCHES * bs
    batches = []
    for s in range(0, B, pool):
        part = perm[s : s + pool]
        part = part[np.argsort(eff[part], kind="stable")]
        batches += [np.sort(part[i : i + bs]) for i in range(0, len(part), bs)]
    order = torch.randperm(len(batches), generator=gen, device="cpu").numpy()
    return [batches[i] for i in order]


def optimizer_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """Flatten an optimiser state into ``name -> tensor`` plus a JSON-able rest."""
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"opt.{pid}.{k}"] = v
            else:
                scalars[f"{pid}.{k}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def load_optimizer(opt: torch.optim.Optimizer, tensors: dict, rest: dict) -> None:
    """Inverse of :func:`optimizer_tensors`."""
    state: dict[int, dict[str, Any]] = {}
    for name, v in tensors.items():
        if not name.startswith("opt."):
            continue
        _, pid, k = name.split(".", 2)
        state.setdefault(int(pid), {})[k] = v
    for name, v in rest.get("scalars", {}).items():
        pid, k = name.split(".", 1)
        state.setdefault(int(pid), {})[k] = v
    opt.load_state_dict({"state": state, "param_groups": rest["param_groups"]})
