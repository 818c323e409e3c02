"""One time step of a trained network in plain NumPy: the live form that never calls torch.

The recurrent network of :mod:`.model` is evaluated by torch over whole sequences
(``predict``); live, one sample at a time, torch's per-call overhead and its thread pool (two
OpenMP threads waiting on each other at every step on a loaded two-core machine) cost far more
than the arithmetic. Here the weights are pulled from the torch module once
(:func:`step_weights`) and the step is a few NumPy matmuls on one thread, with the ensemble
members stacked on a leading axis so that all K members are one batched matmul per layer.

Shapes: K ensemble members, B network rows (F fingers for the ``finger`` and ``shared``
layouts, 1 for ``hand``), D_in inputs, H units, G gates (4 LSTM, 3 GRU), O outputs.

* :func:`step_weights`: ``RecurrentNet`` -> :class:`StepWeights` (float64 NumPy arrays; the
  live stream uses a float32 copy, like torch, which is 2-6x faster at these sizes).
* :func:`network_step`: normalised ``x (B, D_in)`` and the state -> per-member outputs.
* :func:`hand_input`: per-finger features ``(F, D)`` -> network input ``(B, D_in)``.

The gate order is torch's (LSTM i, f, g, o; GRU r, z, n), and so is the arithmetic; the two
forms agree to 1e-6 rad over whole grasps (tested), and the ONNX graph of :mod:`.export` is
built from the same :class:`StepWeights`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "StepWeights",
    "step_weights",
    "initial_state",
    "network_step",
    "hand_input",
]


@dataclass(frozen=True)
class StepWeights:
    """The weights of a :class:`~.model.RecurrentNet`, stacked over its K members.

    Attributes:
        cell: ``"lstm"`` or ``"gru"``.
        w_ih: per layer ``(K, D_l, G H)``, transposed so that ``x @ w_ih`` (D_0 = D_in).
        w_hh: per layer ``(K, H, G H)``.
        b_ih: per layer ``(K, 1, G H)``; for the LSTM it holds ``b_ih + b_hh``.
        b_hh: per layer ``(K, 1, G H)`` (GRU: the recurrent bias, needed apart for the n gate;
            LSTM: zeros, unused).
        head: ``(w (K, in, out), b (K, 1, out))`` per Linear+ReLU layer.
        out_w, out_b: the output layer, ``(K, in, O)`` / ``(K, 1, O)`` (2 O with uncertainty).
        n_out: O.
        uncertainty: the output layer also predicts a log-variance per output.
    """

    cell: str
    w_ih: tuple[np.ndarray, ...]
    w_hh: tuple[np.ndarray, ...]
    b_ih: tuple[np.ndarray, ...]
    b_hh: tuple[np.ndarray, ...]
    head: tuple[tuple[np.ndarray, np.ndarray], ...]
    out_w: np.ndarray
    out_b: np.ndarray
    n_out: int
    uncertainty: bool

    @property
    def members(self) -> int:
        return self.out_w.shape[0]

    @property
    def hidden(self) -> int:
        return self.w_hh[0].shape[1]

    @property
    def layers(self) -> int:
        return len(self.w_ih)

    def astype(self, dtype: Any) -> StepWeights:
        """The same weights in another float type (the ONNX graph is float32)."""

        def c(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a, dtype=dtype)

        return StepWeights(
            cell=self.cell,
            w_ih=tuple(c(a) for a in self.w_ih),
            w_hh=tuple(c(a) for a in self.w_hh),
            b_ih=tuple(c(a) for a in self.b_ih),
            b_hh=tuple(c(a) for a in self.b_hh),
            head=tuple((c(w), c(b)) for w, b in self.head),
            out_w=c(self.out_w),
            out_b=c(self.out_b),
            n_out=self.n_out,
            uncertainty=self.uncertainty,
        )


def step_weights(model: Any) -> StepWeights:
    """Pull the weights of a ``RecurrentNet`` (torch) into stacked float64 arrays, once."""
    from torch import nn

    members = [model] if model._single else list(model.members)
    states = [
        {k: v.detach().cpu().double().numpy() for k, v in m.state_dict().items()} for m in members
    ]  # keys rnn.*, head.i.*, out.* in every member
    cell = model.config.cell

    def stack(key: str, transpose: bool = False) -> np.ndarray:
        a = np.stack([s[key].T if transpose else s[key][None] for s in states])
        return np.ascontiguousarray(a)  # (K, in, out) weights, (K, 1, out) biases

    w_ih, w_hh, b_ih, b_hh = [], [], [], []
    for layer in range(model.config.layers):
        bi, bh = stack(f"rnn.bias_ih_l{layer}"), stack(f"rnn.bias_hh_l{layer}")
        if cell == "lstm":
            bi, bh = bi + bh, np.zeros_like(bh)
        w_ih.append(stack(f"rnn.weight_ih_l{layer}", transpose=True))
        w_hh.append(stack(f"rnn.weight_hh_l{layer}", transpose=True))
        b_ih.append(bi)
        b_hh.append(bh)
    linear = [i for i, mod in enumerate(members[0].head) if isinstance(mod, nn.Linear)]
    head = tuple(
        (stack(f"head.{i}.weight", transpose=True), stack(f"head.{i}.bias")) for i in linear
    )
    return StepWeights(
        cell=cell,
        w_ih=tuple(w_ih),
        w_hh=tuple(w_hh),
        b_ih=tuple(b_ih),
        b_hh=tuple(b_hh),
        head=head,
        out_w=stack("out.weight", transpose=True),
        out_b=stack("out.bias"),
        n_out=model.n_out,
        uncertainty=bool(model.config.uncertainty),
    )


def initial_state(w: StepWeights, rows: int) -> list[np.ndarray]:
    """Zero recurrent state: per layer h (and c for the LSTM), each ``(K, B, H)``."""
    per_layer = 2 if w.cell == "lstm" else 1
    shape = (w.members, rows, w.hidden)
    return [np.zeros(shape, dtype=w.out_w.dtype) for _ in range(per_layer * w.layers)]


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # = 1 / (1 + exp(-x)), without overflow warnings


def network_step(
    w: StepWeights, x: np.ndarray, state: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray | None, list[np.ndarray]]:
    """One time step of every member.

    Args:
        w: the weights.
        x: ``(B, D_in)`` normalised input.
        state: :func:`initial_state` layout (per layer h, c for the LSTM; h for the GRU).
    Returns:
        mean ``(K, B, O)`` and log-variance ``(K, B, O)`` (or None) of the normalised outputs,
        and the new state.
    """
    H = w.hidden
    new: list[np.ndarray] = []
    h_in = x  # (B, D_in), broadcast against (K, D_in, G H)
    for layer in range(w.layers):
        if w.cell == "lstm":
            h, c = state[2 * layer], state[2 * layer + 1]
            z = h_in @ w.w_ih[layer] + h @ w.w_hh[layer] + w.b_ih[layer]  # (K, B, 4 H)
            s = _sigmoid(z)
            c = s[..., H : 2 * H] * c + s[..., :H] * np.tanh(z[..., 2 * H : 3 * H])
            h = s[..., 3 * H :] * np.tanh(c)
            new += [h, c]
        else:
            h = state[layer]
            gi = h_in @ w.w_ih[layer] + w.b_ih[layer]  # (K, B, 3 H)
            gh = h @ w.w_hh[layer] + w.b_hh[layer]
            rz = _sigmoid(gi[..., : 2 * H] + gh[..., : 2 * H])
            n = np.tanh(gi[..., 2 * H :] + rz[..., :H] * gh[..., 2 * H :])
            h = n + rz[..., H:] * (h - n)  # (1 - z) n + z h
            new.append(h)
        h_in = h
    for hw, hb in w.head:
        h_in = np.maximum(h_in @ hw + hb, 0.0)
    y = h_in @ w.out_w + w.out_b  # (K, B, O) or (K, B, 2 O)
    if w.uncertainty:
        return y[..., : w.n_out], np.clip(y[..., w.n_out :], -12.0, 8.0), new
    return y, None, new


def hand_input(feats: np.ndarray, layout: str, eye: np.ndarray | None = None) -> np.ndarray:
    """Per-finger features ``(F, D)`` of one sample -> network input ``(B, D_in)``, the
    one-sample form of :func:`~.model.to_network`."""
    if layout == "finger":
        return feats
    F = feats.shape[0]
    wide = feats.reshape(1, -1)
    if layout == "hand":
        return wide
    eye = np.eye(F) if eye is None else eye
    return np.concatenate([feats, np.broadcast_to(wide, (F, wide.shape[1])), eye], axis=1)
