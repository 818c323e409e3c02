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

from gripstate.training.config import TrainConfig

__all__ = ["SplitTensors", "FitState", "fit", "masked_loss", "choose_buckets", "lr_at"]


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
    """Contact noise and dead sensors, applied to normalised inputs.

    Attributes:
        group: (D_in,) long, contact sensor id of each channel (-1 = not a contact channel);
            ``c`` and ``cmax`` of the same sensor share an id.
        raw_channel: (D_in,) bool, True for the raw contact readings (noise goes there).
        zero: (D_in,) normalised value of a raw 0 reading.
        scale: (D_in,) normalised units per raw unit.
    """

    group: torch.Tensor
    raw_channel: torch.Tensor
    zero: torch.Tensor
    scale: torch.Tensor
    noise: float
    dropout: float

    @property
    def active(self) -> bool:
        return (self.noise > 0 or self.dropout > 0) and bool((self.group >= 0).any())

    def __call__(self, x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        B = x.shape[0]
        if self.noise > 0:
            n = torch.randn(x.shape, generator=gen, device=x.device) * (self.noise * self.scale)
            x = x + torch.where(self.raw_channel, n, torch.zeros_like(n))
        if self.dropout > 0:
            n_groups = int(self.group.max().item()) + 1
            dead = torch.rand((B, n_groups), generator=gen, device=x.device) < self.dropout
            g = self.group.clamp(min=0)
            dead_ch = dead[:, g] & (self.group >= 0)  # (B, D_in)
            x = torch.where(dead_ch[:, None, :], self.zero, x)
        return x


def make_augment(
    names: list[str], x_mean: np.ndarray, x_std: np.ndarray, cfg: TrainConfig, device
) -> Augment:
    """Augmentation from input channel names (``c1``, ``cmax1``, ``A:c1`` ...)."""
    keys: dict[str, int] = {}
    group, raw = [], []
    for n in names:
        prefix, _, feat = n.rpartition(":")
        if feat.startswith("cmax") or (feat.startswith("c") and feat[1:].isalnum()):
            sensor = feat[4:] if feat.startswith("cmax") else feat[1:]
            group.append(keys.setdefault(f"{prefix}:{sensor}", len(keys)))
            raw.append(not feat.startswith("cmax"))
        else:
            group.append(-1)
            raw.append(False)
    t = lambda a, dt=torch.float32: torch.as_tensor(np.asarray(a), dtype=dt, device=device)  # noqa: E731
    return Augment(
        group=t(group, torch.long),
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
    B = data.x.shape[0]
    perm = torch.randperm(B, generator=gen, device="cpu").numpy()
    total = 0.0
    for start in range(0, B, cfg.batch_size):
        idx = np.sort(perm[start : start + cfg.batch_size])
        Tb = int(data.eff[idx].max())
        idx_t = torch.as_tensor(idx, device=data.x.device)
        n = float(data.m[idx_t, :Tb].sum())
        if n == 0:
            continue
        opt.zero_grad(set_to_none=True)
        total += run(idx_t, Tb, n) * n / n_total
        step()
    return total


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
