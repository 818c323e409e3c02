"""The live NumPy step with its arithmetic laid out for one sample at a time.

:func:`.step.network_step` is the readable reference: a dozen small NumPy calls per layer,
each allocating its result. At these sizes (tens of units, one to three rows, a few ensemble
members) a NumPy call costs about a microsecond whatever it computes, so the live step's time
is the number of calls, not the arithmetic. :class:`FastStep` computes the same numbers with
fewer calls and no allocation inside the recurrent cell:

* the input and the previous h share one buffer ``xh (K, B, D + H)``, so the four LSTM gates
  are one matmul ``[x, h] @ [W_ih; W_hh] + b`` (``(K, B, D+H) @ (K, D+H, 4H)``);
* sigmoid(z) = 0.5 + 0.5 tanh(z / 2): the i, f and o gate columns of the weights are scaled by
  1/2 once, so one ``tanh`` over all 4H gate values and one multiply-add give the three
  sigmoid gates and the tanh of the cell input together;
* the cell update writes ``c`` and ``h`` in place (``h`` straight into its slot of ``xh``);
* :class:`FastInput` writes the features of :class:`~.features.FeatureStream` straight into
  the network input's columns (:func:`.step.hand_input`'s layout), without concatenation;
* the input and output normalisations are folded into the first and the output layer's
  weights, so the features go straight into the network's float32 input slot and the members'
  outputs come out in rad.

Only the LSTM is laid out this way (every preset uses it); :class:`~.streams.NumpyStream`
keeps :func:`.step.network_step` for the GRU. The two forms agree to float32 rounding over
whole grasps (tested), and :class:`~.streams.NumpyStream` is tested against torch's own step.

Shapes: K members, B network rows (F fingers, or 1 for the ``hand`` layout), D network inputs,
H units, O outputs (2 O with a variance head).
"""

from __future__ import annotations

import numpy as np

from gripstate.estimators.networks.config import NetworkConfig
from gripstate.estimators.networks.features import feature_width
from gripstate.estimators.networks.step import StepWeights
from gripstate.hand import Hand

__all__ = ["FastInput", "FastStep"]


class FastStep:
    """One time step of an LSTM :class:`~.step.StepWeights`, with preallocated buffers.

    The normalisations are folded into the weights once (in float64, then cast to float32):
    the input ``(x - m) / s`` into the first layer, ``x @ (W / s) + (b - (m / s) @ W)``; the
    output ``y_n * y_std + y_mean`` into the output layer's mean columns. So the input slot
    :attr:`x_in` takes the raw features and the step returns each member's estimate in rad.

    Write the raw input ``(B, D)`` into ``x_in[0]`` (member 0's slot; :meth:`step` copies it to
    the other members), then call :meth:`step`, which returns ``(K, B, O)`` (``2 O`` with a
    variance head: rad, then the normalised log-variance) float32. The returned array is a
    buffer that the next step overwrites: copy it (any arithmetic on it does) before keeping it.
    """

    def __init__(
        self,
        w: StepWeights,
        rows: int,
        x_mean: np.ndarray,
        x_std: np.ndarray,
        y_mean: np.ndarray | None = None,
        y_std: np.ndarray | None = None,
    ) -> None:
        if w.cell != "lstm":
            raise ValueError(f"FastStep: expected an LSTM, got {w.cell!r}")
        f32, f64 = np.float32, np.float64
        K, H, B = w.members, w.hidden, rows
        self.K, self.H, self.B = K, H, B
        D = self.D = w.w_ih[0].shape[1]
        # sigmoid(z) = 0.5 + 0.5 tanh(z / 2): gates i, f, o (torch order i, f, g, o) get their
        # pre-activation halved in the weights, then s = tanh(.) * a + o0 per column
        half = np.ones(4 * H)
        half[: 2 * H] = 0.5
        half[3 * H :] = 0.5
        self._a = half.astype(f32)  # (4H,) 0.5 on sigmoid columns, 1 on the cell input
        self._o0 = np.where(half == 0.5, 0.5, 0.0).astype(f32)
        inv = 1.0 / np.asarray(x_std, f64)  # (D,)
        shift = np.asarray(x_mean, f64) * inv
        self._W, self._b, self._xh, self._z, self._c, self._h, self._tmp = (
            [],
            [],
            [],
            [],
            [],
            [],
            [],
        )
        for layer in range(w.layers):
            w_ih, b = w.w_ih[layer].astype(f64), w.b_ih[layer].astype(f64)  # (K, D_l, 4H)
            if layer == 0:  # fold the input normalisation: x_n @ W = x @ (W / s) - (m / s) @ W
                b = b - (shift @ w_ih)[:, None, :]
                w_ih = w_ih * inv[None, :, None]
            W = np.concatenate([w_ih, w.w_hh[layer].astype(f64)], axis=1) * half  # (K, D+H, 4H)
            self._W.append(np.ascontiguousarray(W, dtype=f32))
            self._b.append(np.ascontiguousarray(b * half, dtype=f32))  # (K, 1, 4H)
            d_l = w_ih.shape[1]
            xh = np.zeros((K, B, d_l + H), f32)
            self._xh.append(xh)
            self._h.append(xh[..., d_l:])  # h lives in its recurrent slot, (K, B, H) view
            self._z.append(np.zeros((K, B, 4 * H), f32))
            self._c.append(np.zeros((K, B, H), f32))
            self._tmp.append(np.zeros((K, B, H), f32))
        self._gates = [
            (z[..., :H], z[..., H : 2 * H], z[..., 2 * H : 3 * H], z[..., 3 * H :]) for z in self._z
        ]  # i, f, g, o views of each z buffer
        self._head = [  # (weights (K, in, out), bias (K, 1, out), output buffer (K, B, out))
            (
                np.ascontiguousarray(hw, f32),
                np.ascontiguousarray(hb, f32),
                np.zeros((K, B, hw.shape[2]), f32),
            )
            for hw, hb in w.head
        ]
        out_w, out_b = w.out_w.astype(f64).copy(), w.out_b.astype(f64).copy()
        n = w.n_out
        if y_std is not None:  # fold the output normalisation into the mean columns
            out_w[..., :n] *= np.asarray(y_std, f64)
            out_b[..., :n] = out_b[..., :n] * np.asarray(y_std, f64) + np.asarray(y_mean, f64)
        self._out_w = np.ascontiguousarray(out_w, f32)
        self._out_b = np.ascontiguousarray(out_b, f32)
        self._y = np.zeros((K, B, self._out_w.shape[2]), f32)
        self.x_in = self._xh[0][..., :D]  # (K, B, D) view: the raw input slot of layer 0

    def reset(self) -> None:
        """Zero recurrent state (h and c of every layer and member)."""
        for h, c in zip(self._h, self._c, strict=True):
            h[...] = 0.0
            c[...] = 0.0

    def step(self) -> np.ndarray:
        """The raw input in ``x_in[0]`` -> members' outputs ``(K, B, O)`` (a buffer)."""
        if self.K > 1:
            self.x_in[1:] = self.x_in[0]
        a, o0 = self._a, self._o0
        n = len(self._W)
        for layer in range(n):
            z, c, tmp, h = self._z[layer], self._c[layer], self._tmp[layer], self._h[layer]
            np.matmul(self._xh[layer], self._W[layer], out=z)  # (K, B, 4H) = [x, h] @ W
            z += self._b[layer]
            np.tanh(z, out=z)
            z *= a
            z += o0  # i, f, o: sigmoid; g: tanh
            i, f, g, o = self._gates[layer]
            np.multiply(f, c, out=c)
            np.multiply(i, g, out=tmp)
            c += tmp  # c = f c + i g
            np.tanh(c, out=tmp)
            np.multiply(o, tmp, out=h)  # h = o tanh(c)
            if layer + 1 < n:
                self._xh[layer + 1][..., : self.H] = h
        top = self._h[-1]
        for hw, hb, buf in self._head:
            np.matmul(top, hw, out=buf)
            buf += hb
            np.maximum(buf, 0.0, out=buf)  # ReLU
            top = buf
        np.matmul(top, self._out_w, out=self._y)
        self._y += self._out_b
        return self._y


class FastInput:
    """The raw network input ``(B, D)`` of one sample: :class:`~.features.FeatureStream`
    followed by :func:`~.step.hand_input`, written into one preallocated float64 buffer.

    For the features ``g``, ``c``, ``dg`` and ``cmax`` (the base-estimate features come from
    their own estimator's stream; :class:`~.streams.NumpyStream` uses the general form then).
    ``out`` is the buffer to write (e.g. :attr:`FastStep.x_in` ``[0]``, float32), else one of
    its own (float64); ``step`` returns it, and the next call overwrites it.
    """

    def __init__(self, config: NetworkConfig, hand: Hand, out: np.ndarray | None = None) -> None:
        if config.base_estimates:
            raise ValueError("FastInput: base-estimate features need FeatureStream")
        F, S = hand.n_fingers, hand.n_sensors
        self.F, self.S, self.layout = F, S, config.layout
        cols: dict[str, slice] = {}
        start = 0
        for name in config.features:
            width = feature_width(name, hand)
            cols[name] = slice(start, start + width)
            start += width
        D = start
        self._cols = cols
        width = {"finger": D, "hand": F * D, "shared": D + F * D + F}[config.layout]
        rows = 1 if config.layout == "hand" else F
        if out is None:
            out = np.zeros((rows, width))
        if out.shape != (rows, width):
            raise ValueError(f"FastInput: out {out.shape}, expected {(rows, width)}")
        self._x = out  # (B, D_in): the network input, written in place
        # the per-finger features (F, D): a view of the input where the layout allows
        if config.layout == "finger":
            self._feats = out
        elif config.layout == "hand":
            self._feats = out.reshape(F, D)  # a view: the input is the flat features
            if not np.shares_memory(self._feats, out):
                raise ValueError("FastInput: out must have contiguous rows")
        else:
            self._feats = out[:, :D]
        if config.layout == "shared":  # own features, the whole hand's, a one-hot finger id
            out[:, D + F * D :] = np.eye(F)
            self._wide = out[:, D : D + F * D]
        self._g = np.zeros(F)
        self._c = np.zeros((F, S))
        self._g_prev = np.zeros(F)
        self._cmax = np.zeros((F, S))
        self._peak = np.zeros(F)  # the motor's highest position this closing, counts
        self._retreat = config.cmax_retreat
        self._D = D
        self.reset()

    def reset(self) -> None:
        self._first = True

    def step(self, g: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``g (F,)`` counts, ``c (F, S)`` in [0, 1] -> the network input ``(B, D)`` (raw
        features in the ``out`` buffer)."""
        cols, feats = self._cols, self._feats
        gv, cv = self._g, self._c
        gv[:] = np.reshape(g, self.F)
        cv[:] = np.reshape(c, (self.F, self.S))
        if self._first:  # dg = 0 and cmax = c at a grasp's first sample
            self._g_prev[:] = gv
            self._peak[:] = gv
            self._cmax[:] = cv
            self._first = False
        else:  # features.contact_max, one sample
            start = gv < self._peak - self._retreat
            np.maximum(self._peak, gv, out=self._peak)
            np.maximum(self._cmax, cv, out=self._cmax)
            if start.any():
                self._peak[start] = gv[start]
                self._cmax[start] = cv[start]
        if "g" in cols:
            feats[:, cols["g"].start] = gv
        if "c" in cols:
            feats[:, cols["c"]] = cv
        if "dg" in cols:
            np.subtract(gv, self._g_prev, out=feats[:, cols["dg"].start])
        if "cmax" in cols:
            feats[:, cols["cmax"]] = self._cmax
        self._g_prev[:] = gv
        if self.layout == "shared":
            self._wide[:] = feats.reshape(1, -1)
        return self._x
