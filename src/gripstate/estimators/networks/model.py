"""The recurrent network and the array plumbing around it (layout, targets, normalisation).

Shapes: N grasps, T samples, F fingers, D features per finger, J joints per finger.
Network input ``x (B, T, D_in)`` and output ``y (B, T, O)``:

* layout ``"finger"``: B = N * F (row ``n * F + f``, grasp-major), D_in = D, O = J.
* layout ``"hand"``:   B = N,                                      D_in = F * D, O = F * J.
* layout ``"shared"``: B = N * F, D_in = D + F * D + F (own features, the hand's, finger id),
  O = J.

With ``uncertainty`` the last layer has 2 * O outputs: the mean and the log-variance of each
(normalised) target.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from gripstate.estimators.networks.config import NetworkConfig

__all__ = [
    "RecurrentNet",
    "Normalisation",
    "to_network",
    "from_network",
    "io_sizes",
    "target_layout",
]


def io_sizes(
    config: NetworkConfig, n_fingers: int, d_finger: int, n_joints: int
) -> tuple[int, int]:
    """(D_in, O) of the network for a hand with ``n_fingers`` fingers."""
    if config.layout == "finger":
        return d_finger, n_joints
    if config.layout == "shared":
        return d_finger + n_fingers * d_finger + n_fingers, n_joints
    return n_fingers * d_finger, n_fingers * n_joints


def target_layout(layout: str) -> str:
    """The layout of the outputs: per finger for ``finger`` and ``shared``, else ``hand``."""
    return "hand" if layout == "hand" else "finger"


def to_network(a: np.ndarray, layout: str) -> np.ndarray:
    """Per-finger arrays ``(N, T, F, K)`` -> network layout ``(B, T, K')``."""
    N, T, F, K = a.shape
    if layout == "finger":
        return np.moveaxis(a, 2, 1).reshape(N * F, T, K)
    if layout == "shared":
        own = np.moveaxis(a, 2, 1).reshape(N * F, T, K)
        hand = np.repeat(a.reshape(N, T, F * K), F, axis=0)  # row n * F + f -> grasp n
        ident = np.broadcast_to(np.tile(np.eye(F), (N, 1))[:, None, :], (N * F, T, F))
        return np.concatenate([own, hand, ident], axis=-1)
    return a.reshape(N, T, F * K)


def from_network(y: np.ndarray, layout: str, n_fingers: int) -> np.ndarray:
    """Network layout ``(B, T, O)`` -> per-finger ``(N, T, F, J)``."""
    B, T, n_out = y.shape
    if layout in ("finger", "shared"):
        return np.moveaxis(y.reshape(B // n_fingers, n_fingers, T, n_out), 1, 2)
    return y.reshape(B, T, n_fingers, n_out // n_fingers)


class _Member(nn.Module):
    """LSTM/GRU layers, then Linear+ReLU layers, then a linear output (nanoGPT-flat)."""

    def __init__(self, config: NetworkConfig, n_in: int, n_out: int) -> None:
        super().__init__()
        cell = nn.LSTM if config.cell == "lstm" else nn.GRU
        self.rnn = cell(
            n_in,
            config.hidden,
            num_layers=config.layers,
            batch_first=True,
            dropout=config.dropout if config.layers > 1 else 0.0,
        )
        layers: list[nn.Module] = []
        width = config.hidden
        for h in config.head:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.head = nn.Sequential(*layers)
        self.out = nn.Linear(width, n_out * (2 if config.uncertainty else 1))

    def forward(self, x: torch.Tensor, state: Any = None) -> tuple[torch.Tensor, Any]:
        h, state = self.rnn(x, state)  # (B, T, H)
        return self.out(self.head(h)), state  # (B, T, O) or (B, T, 2 O)


class RecurrentNet(nn.Module):
    """The network of a :class:`NetworkConfig`: one member, or an ensemble of ``ensemble``
    independently initialised members whose outputs are averaged.

    With one member the parameters are ``rnn.*``, ``head.*``, ``out.*`` (the paper's networks);
    an ensemble has ``members.k.rnn.*`` ... Each member is trained on its own loss (the mean of
    the members' losses), so they stay diverse; the estimate is their mean, and with
    ``uncertainty`` the variance is the mean of their variances plus the variance of their
    means.
    """

    def __init__(self, config: NetworkConfig, n_in: int, n_out: int) -> None:
        super().__init__()
        self.config = config
        self.n_in, self.n_out = n_in, n_out
        if config.ensemble == 1:
            m = _Member(config, n_in, n_out)
            self.rnn, self.head, self.out = m.rnn, m.head, m.out
            self._single = True
        else:
            self.members = nn.ModuleList(
                _Member(config, n_in, n_out) for _ in range(config.ensemble)
            )
            self._single = False

    def _members(self) -> list[Any]:
        if self._single:
            return [None]
        return list(self.members)

    def _run(self, k: int, x: torch.Tensor, state: Any) -> tuple[torch.Tensor, Any]:
        if self._single:
            h, state = self.rnn(x, state)
            return self.out(self.head(h)), state
        return self.members[k](x, state)

    def forward_members(
        self, x: torch.Tensor, state: Any = None
    ) -> tuple[torch.Tensor, torch.Tensor | None, Any]:
        """x (B, T, D_in) -> per-member mean (K, B, T, O), log-variance (K, B, T, O) or None,
        and the recurrent state (a list over members)."""
        K = len(self._members())
        states = state if state is not None else [None] * K
        outs, new = [], []
        for k in range(K):
            y, s = self._run(k, x, states[k])
            outs.append(y)
            new.append(s)
        y = torch.stack(outs)  # (K, B, T, O) or (K, B, T, 2 O)
        if self.config.uncertainty:
            mean, logvar = y.split(self.n_out, dim=-1)
            return mean, logvar.clamp(-12.0, 8.0), new
        return y, None, new

    def forward(
        self, x: torch.Tensor, state: Any = None
    ) -> tuple[torch.Tensor, torch.Tensor | None, Any]:
        """x (B, T, D_in) normalised -> mean (B, T, O), log-variance (B, T, O) or None, state."""
        mean, logvar, state = self.forward_members(x, state)
        if mean.shape[0] == 1:
            return mean[0], None if logvar is None else logvar[0], state
        mu = mean.mean(0)
        if logvar is None:
            return mu, None, state
        var = torch.exp(logvar).mean(0) + mean.var(0, unbiased=False)
        return mu, torch.log(var), state


@dataclass
class Normalisation:
    """Affine maps stored with a model: x_n = (x - x_mean) / x_std, y = y_n * y_std + y_mean.

    Attributes:
        x_mean, x_std: (D_in,) per input channel.
        y_mean, y_std: (O,) per output channel (rad, of the residual when there is one).
        x_names: (D_in,) channel names, for checks and messages.
    """

    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray
    x_names: list[str]

    @classmethod
    def fit(cls, x: np.ndarray, x_valid: np.ndarray, y: np.ndarray, names: list[str]):
        """From inputs ``x (B, T, D_in)`` where ``x_valid (B, T)`` and targets ``y (B, T, O)``
        (NaN where missing). Constant channels get std 1."""
        xs = x[x_valid]
        x_mean, x_std = xs.mean(0), xs.std(0)
        yf = y.reshape(-1, y.shape[-1])
        with warnings.catch_warnings():  # a joint with no ground truth: NaN, replaced below
            warnings.simplefilter("ignore", RuntimeWarning)
            y_mean, y_std = np.nanmean(yf, 0), np.nanstd(yf, 0)
        y_mean = np.nan_to_num(y_mean, nan=0.0)
        y_std = np.nan_to_num(y_std, nan=1.0)
        return cls(
            x_mean=x_mean,
            x_std=np.where(x_std > 1e-8, x_std, 1.0),
            y_mean=y_mean,
            y_std=np.where(y_std > 1e-8, y_std, 1.0),
            x_names=list(names),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "x_names": list(self.x_names),
            "x_mean": self.x_mean.tolist(),
            "x_std": self.x_std.tolist(),
            "y_mean": self.y_mean.tolist(),
            "y_std": self.y_std.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "normalisation") -> Normalisation:
        try:
            out = cls(
                x_mean=np.asarray(d["x_mean"], dtype=np.float64),
                x_std=np.asarray(d["x_std"], dtype=np.float64),
                y_mean=np.asarray(d["y_mean"], dtype=np.float64),
                y_std=np.asarray(d["y_std"], dtype=np.float64),
                x_names=[str(n) for n in d["x_names"]],
            )
        except KeyError as e:
            raise ValueError(f"{source}: missing field {e.args[0]!r}") from None
        except (TypeError, ValueError) as e:
            raise ValueError(f"{source}: malformed normalisation ({e})") from None
        for name in ("x_mean", "x_std", "y_mean", "y_std"):
            a = getattr(out, name)
            if a.ndim != 1 or not np.all(np.isfinite(a)):
                raise ValueError(f"{source}: field {name!r} must be a list of finite numbers")
        if not (out.x_mean.shape == out.x_std.shape == (len(out.x_names),)):
            raise ValueError(f"{source}: x_mean, x_std and x_names differ in length")
        if out.y_mean.shape != out.y_std.shape:
            raise ValueError(f"{source}: y_mean and y_std differ in length")
        if np.any(out.x_std <= 0) or np.any(out.y_std <= 0):
            raise ValueError(f"{source}: standard deviations must be positive")
        return out

    def x(self, x: np.ndarray) -> np.ndarray:
        return (x - self.x_mean) / self.x_std

    def y(self, y_n: np.ndarray) -> np.ndarray:
        return y_n * self.y_std + self.y_mean
