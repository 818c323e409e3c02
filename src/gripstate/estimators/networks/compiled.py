"""The live step of an LSTM network as one compiled call (Numba), the ``"numba"`` backend.

:class:`~.fast.FastStep` brought the NumPy step down to about twenty NumPy calls, and at these
sizes each call costs a microsecond or more whatever it computes, more on a busy machine. Here
the whole sample, from the raw motor positions and contacts to the clipped joint angles and
their standard deviation, is one function compiled by Numba, so the step costs one call plus
the arithmetic (the gripstate ensemble: four members of a 48-unit LSTM over three finger
rows, about 0.2 M multiply-adds).

The arithmetic is :class:`~.fast.FastStep`'s, on its folded float32 weights (input and output
normalisations inside; the sigmoid gates' pre-activations halved, so that sigmoid(z) = 0.5 +
0.5 tanh(z / 2) and all four gates take one tanh), with tanh as a rational function (below)
instead of a library call. The features of :class:`~.fast.FastInput` are built
in the kernel from a *pool* of this sample's values,

    pool = [g (F), c (F*S), dg (F), cmax (F*S), base estimates (n_base * F * J), 0, 1]

(the base estimates, e.g. the analytical model's angles of the shipped pretrained network, come
from their own estimators' streams, stepped in Python before the call; NaN is 0 in the pool as
in :class:`~.features.FeatureStream`) and a table ``index (B, D_in)`` that says which pool
entry each network input is (the one-hot finger ids of the ``shared`` layout are the 0 and 1
at the end). Per member k and row b:

    z = b + [x, h] @ W                          (4H,)  (gates i, f, g, o; i, f, o halved)
    i, f, o = 0.5 + 0.5 tanh(z_i, z_f, z_o);  g = tanh(z_g)
    c = f c + i g;  h = o tanh(c)
    y = relu(... relu(h @ W_1 + b_1) ...) @ W_out + b_out   (O,) rad (2 O with a variance head)

then the ensemble mean, the variance (spread of the members' means, mean of their head
variances, or both), the clip to the joint limits and its counts.

Numba is optional (``pip install 'gripstate[fast]'``): :func:`numba_available` says whether it
imports, and ``stream(backend="auto")`` falls back to NumPy without it. The kernel compiles when
the first stream is made (about 4 s on 2 cores; then from Numba's on-disk cache where it can
write one), never inside the live loop. It agrees with the NumPy step to float32 rounding
(tests/estimators/test_estimators_compiled.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gripstate.estimators.networks.config import NetworkConfig
from gripstate.estimators.networks.features import feature_width
from gripstate.hand import Hand

__all__ = ["numba_available", "input_index", "tanh_rational", "CompiledStep", "STD_SOURCES"]

# the std source codes of the kernel (``None`` -> 0: no std)
STD_SOURCES = {None: 0, "head": 1, "spread": 2, "total": 3, "constant": 4}


def numba_available() -> bool:
    """Whether Numba (the ``fast`` extra) can be imported."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def input_index(config: NetworkConfig, hand: Hand) -> np.ndarray:
    """``(B, D_in)`` int64: the pool entry of each network input (see the module docstring).

    The per-finger features are ``config.features`` in order (``g``: 1, ``c``: S, ``dg``: 1,
    ``cmax``: S, a base estimate: J columns); the layouts are those of
    :func:`.step.hand_input`. The base estimates are ``config.base_estimates`` in order.
    """
    F, S, J = hand.n_fingers, hand.n_sensors, hand.n_joints
    base = {n: 2 * F + 2 * F * S + k * F * J for k, n in enumerate(config.base_estimates)}
    zero = 2 * F + 2 * F * S + len(base) * F * J
    one = zero + 1

    def finger(f: int) -> list[int]:
        cols: list[int] = []
        for name in config.features:
            if name == "g":
                cols.append(f)
            elif name == "c":
                cols += [F + f * S + s for s in range(S)]
            elif name == "dg":
                cols.append(F + F * S + f)
            elif name == "cmax":
                cols += [2 * F + F * S + f * S + s for s in range(S)]
            elif name in base:
                cols += [base[name] + f * J + j for j in range(J)]
            else:
                raise ValueError(f"input_index: unknown feature {name!r}")
        return cols

    width = sum(feature_width(n, hand) for n in config.features)
    rows = [finger(f) for f in range(F)]
    if any(len(r) != width for r in rows):
        raise ValueError("input_index: feature widths disagree with the hand")
    whole = [i for r in rows for i in r]
    if config.layout == "finger":
        table = rows
    elif config.layout == "hand":
        table = [whole]
    else:  # shared: own features, the whole hand's, a one-hot finger id
        table = [rows[f] + whole + [one if k == f else zero for k in range(F)] for f in range(F)]
    return np.asarray(table, dtype=np.int64)


# tanh(x) ~ x P(x^2) / Q(x^2) on |x| <= 7.905 (float32 accuracy: within 4e-7 of tanh, tested),
# the rational approximation of Eigen's ptanh_float (coefficients from Eigen,
# Eigen/src/Core/MathFunctionsImpl.h). Unlike a call of libm's tanh, it is arithmetic only,
# so the gate loops vectorise; libm's scalar tanh was most of the step's time.
TANH_CLAMP = 7.90531110763549805
TANH_P = (
    4.89352455891786e-03,
    6.37261928875436e-04,
    1.48572235717979e-05,
    5.12229709037114e-08,
    -8.60467152213735e-11,
    2.00018790482477e-13,
    -2.76076847742355e-16,
)
TANH_Q = (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04, 1.19825839466702e-06)


def tanh_rational(x: np.ndarray) -> np.ndarray:
    """The kernel's tanh in NumPy (float32), for tests: ``x`` any shape -> same shape."""
    x = np.clip(np.asarray(x, np.float32), -TANH_CLAMP, TANH_CLAMP)
    x2 = x * x
    p = np.float32(TANH_P[6])
    for coef in TANH_P[5::-1]:
        p = p * x2 + np.float32(coef)
    q = np.float32(TANH_Q[3])
    for coef in TANH_Q[2::-1]:
        q = q * x2 + np.float32(coef)
    return x * p / q


_KERNEL: Any = None


def _kernel() -> Any:
    """The compiled step (compiled, or loaded from Numba's cache, by the first stream)."""
    global _KERNEL
    if _KERNEL is None:
        try:
            _KERNEL = _build_kernel(cache=True)
        except RuntimeError:  # Numba finds no writable cache folder (a read-only install)
            _KERNEL = _build_kernel(cache=False)
    return _KERNEL


def _build_kernel(cache: bool) -> Any:
    """The kernel; ``cache``: keep the compiled code in Numba's on-disk cache."""
    import math

    import numba

    # The network's arithmetic (tanh, affine, network) is compiled with full fast-math, which
    # lets the compiler assume no NaN (the gate loops vectorise; without it the step was 2x
    # slower). So NaN never reaches it: step(), compiled without "nnan"/"ninf", marks a row
    # whose input holds a NaN as poisoned and gives it NaN outputs until the next reset,
    # which is what NaN does in the NumPy step (it stays in the recurrent state).
    fast = True
    exact = {"reassoc", "contract", "nsz", "arcp", "afn"}
    f32 = np.float32
    cl = f32(TANH_CLAMP)
    p0, p1, p2, p3, p4, p5, p6 = (f32(v) for v in TANH_P)
    q0, q1, q2, q3 = (f32(v) for v in TANH_Q)
    half = f32(0.5)

    @numba.njit(cache=cache, nogil=True, fastmath=fast, inline="always")
    def tanh(x):
        x = min(max(x, -cl), cl)
        x2 = x * x
        p = x * (p0 + x2 * (p1 + x2 * (p2 + x2 * (p3 + x2 * (p4 + x2 * (p5 + x2 * p6))))))
        return p / (q0 + x2 * (q1 + x2 * (q2 + x2 * q3)))

    @numba.njit(cache=cache, nogil=True, fastmath=fast)
    def affine(x, W, bias, z):
        """z (B, G) = bias (G,) + x (B, n) @ W (n, G), all C-contiguous. Four inputs at a time:
        each pass over a row of z does four multiply-adds per load and store of z, and the
        inner loop over the outputs vectorises (about 2x a one-input loop here)."""
        B, n = x.shape
        G = W.shape[1]
        n4 = n - n % 4
        for b in range(B):
            zb, xb = z[b], x[b]
            for j in range(G):
                zb[j] = bias[j]
            for i in range(0, n4, 4):
                w0, w1, w2, w3 = W[i], W[i + 1], W[i + 2], W[i + 3]
                x0, x1, x2, x3 = xb[i], xb[i + 1], xb[i + 2], xb[i + 3]
                for j in range(G):
                    zb[j] += x0 * w0[j] + x1 * w1[j] + x2 * w2[j] + x3 * w3[j]
            for i in range(n4, n):
                wi, v = W[i], xb[i]
                for j in range(G):
                    zb[j] += v * wi[j]

    @numba.njit(cache=cache, nogil=True, fastmath=fast)
    def network(P, Z, plan, n_layers, K, B):
        """The LSTM layers, head and output of every member (inputs already in place)."""
        # ---- the plan: one row per layer, [weights, bias, inputs, outputs, then buffers]:
        # LSTM layers [W, b, n_in, 4H, xh, z, c, h], head layers [W, b, n_in, n_out, buf],
        # the output layer last [W, b, n_in, n_y, y]; offsets into P (weights) and Z (state)
        n_rows = plan.shape[0]
        for k in range(K):
            for layer in range(n_layers):
                r = plan[layer]
                n_in, G = r[2], r[3]
                H = G // 4
                W = P[r[0] : r[0] + K * n_in * G].reshape((K, n_in, G))
                bias = P[r[1] : r[1] + K * G].reshape((K, G))
                xh = Z[r[4] : r[4] + K * B * n_in].reshape((K, B, n_in))
                z = Z[r[5] : r[5] + K * B * G].reshape((K, B, G))
                cc = Z[r[6] : r[6] + K * B * H].reshape((K, B, H))
                hh = Z[r[7] : r[7] + K * B * H].reshape((K, B, H))
                affine(xh[k], W[k], bias[k], z[k])  # (B, 4H) = b + [x, h] @ W
                d_l = n_in - H
                for b in range(B):
                    zb = z[k, b]
                    for j in range(G):
                        zb[j] = tanh(zb[j])
                    cb, hb, xb = cc[k, b], hh[k, b], xh[k, b]
                    for j in range(H):  # i, f, o: sigmoid(z) = 0.5 + 0.5 tanh(z / 2)
                        i_ = half + half * zb[j]
                        f_ = half + half * zb[H + j]
                        o_ = half + half * zb[3 * H + j]
                        cn = f_ * cb[j] + i_ * zb[2 * H + j]  # c = f c + i g
                        cb[j] = cn
                        h = o_ * tanh(cn)  # h = o tanh(c)
                        hb[j] = h
                        xb[d_l + j] = h
                if layer + 1 < n_layers:  # the next layer's input slot
                    nx = plan[layer + 1]
                    xn = Z[nx[4] : nx[4] + K * B * nx[2]].reshape((K, B, nx[2]))
                    for b in range(B):
                        for j in range(H):
                            xn[k, b, j] = hh[k, b, j]
            r = plan[n_layers - 1]
            H = r[3] // 4
            top = Z[r[7] : r[7] + K * B * H].reshape((K, B, H))[k]  # (B, H)
            for row in range(n_layers, n_rows):
                r = plan[row]
                n_in, n_o = r[2], r[3]
                W = P[r[0] : r[0] + K * n_in * n_o].reshape((K, n_in, n_o))
                bias = P[r[1] : r[1] + K * n_o].reshape((K, n_o))
                buf = Z[r[4] : r[4] + K * B * n_o].reshape((K, B, n_o))[k]
                affine(top, W[k], bias[k], buf)
                if row + 1 < n_rows:  # a head layer: ReLU (NaN stays NaN, as np.maximum)
                    for b in range(B):
                        for j in range(n_o):
                            if buf[b, j] < 0.0:
                                buf[b, j] = 0.0
                top = buf  # the last: (B, O) rad, or (B, 2 O) with the log-variance

    @numba.njit(cache=cache, nogil=True, fastmath=exact)
    def step(g, c, base, feat, pool, index, P, Z, plan, meta, consts, out):
        """base (n_base, F, J) rad; meta = [LSTM layers, K, B, O, variance head, std source,
        residual base (-1: none)]; consts = [var_unit (O), scale, lo, hi (F*J each), cmax
        retreat (counts)]; out (2, F, J) = q, std. Returns the clip counts ((-1, -1): g or c
        does not fit)."""
        n_layers, K, B, n_out = meta[0], meta[1], meta[2], meta[3]
        uncertainty, source, residual = meta[4], meta[5], meta[6]
        F, S = c.shape
        q, std = out[0], out[1]
        Fq, J = q.shape
        FJ = Fq * J
        n_base = base.shape[0]
        if g.shape[0] != Fq or F != Fq or pool.shape[0] != 2 * F + 2 * F * S + n_base * FJ + 2:
            return -1, -1  # the caller raises: g or c does not fit the hand
        var_unit = consts[:n_out]
        scale = consts[n_out : n_out + FJ].reshape((Fq, J))
        lo = consts[n_out + FJ : n_out + 2 * FJ].reshape((Fq, J))
        hi = consts[n_out + 2 * FJ : n_out + 3 * FJ].reshape((Fq, J))
        retreat = consts[n_out + 3 * FJ]
        # ---- features: feat = [g_prev (F), cmax (F*S), poisoned (B), peak (F), first]; pool
        # as in the docstring; cmax as features.contact_max
        first = feat[feat.shape[0] - 1] > 0.5
        p0 = F + F * S + B
        for f in range(F):
            gf = g[f]
            if first:
                feat[f] = gf
            pool[f] = gf
            pool[F + F * S + f] = gf - feat[f]  # dg
            feat[f] = gf
            peak = feat[p0 + f]
            start = first or gf < peak - retreat
            if start or gf > peak or gf != gf:  # np.maximum, NaN included
                peak = gf
            feat[p0 + f] = peak
            for s in range(S):
                v = c[f, s]
                m = feat[F + f * S + s]
                if start or v > m or v != v:  # np.maximum, NaN included
                    m = v
                feat[F + f * S + s] = m
                pool[F + f * S + s] = v
                pool[2 * F + F * S + f * S + s] = m
        feat[feat.shape[0] - 1] = 0.0
        b0 = 2 * F + 2 * F * S
        for m in range(n_base):
            for f in range(F):
                for j in range(J):
                    v = base[m, f, j]
                    pool[b0 + m * FJ + f * J + j] = 0.0 if v != v else v  # NaN -> 0
        # ---- the network input of every member; a row with a NaN input is poisoned
        r0 = plan[0]
        xh0 = Z[r0[4] : r0[4] + K * B * r0[2]].reshape((K, B, r0[2]))
        D0 = index.shape[1]
        poisoned = feat[F + F * S : F + F * S + B]
        for b in range(B):
            for j in range(D0):
                v = pool[index[b, j]]
                if v != v:
                    poisoned[b] = 1.0
                    v = 0.0  # NaN never enters the fast-math network
                v = f32(v)
                for k in range(K):
                    xh0[k, b, j] = v
        network(P, Z, plan, n_layers, K, B)
        n_rows = plan.shape[0]
        # ---- ensemble mean and variance (rad^2), clip, counts
        r = plan[n_rows - 1]
        y = Z[r[4] : r[4] + K * B * r[3]].reshape((K, B, r[3]))
        for b in range(B):
            if poisoned[b] > 0.5:
                for k in range(K):
                    for j in range(y.shape[2]):
                        y[k, b, j] = np.nan
        clipped_values = 0
        clipped_fingers = 0
        for f in range(Fq):
            over = False
            for j in range(J):
                n = f * J + j
                b, o = n // n_out, n % n_out
                mu = 0.0
                for k in range(K):
                    mu += y[k, b, o]
                mu /= K
                if source != 0:
                    spread = 0.0
                    head = 0.0
                    if source == 2 or source == 3:
                        for k in range(K):
                            d = y[k, b, o] - mu
                            spread += d * d
                        spread /= K
                    if uncertainty != 0 and (source == 1 or source == 3):
                        for k in range(K):
                            lv = min(max(y[k, b, n_out + o], -12.0), 8.0)
                            head += math.exp(lv)
                        head = head / K * var_unit[o]
                    var = 1.0 if source == 4 else head + spread
                    std[f, j] = math.sqrt(var) * scale[f, j]
                if residual >= 0:  # the network estimates the base estimate's error
                    mu += base[residual, f, j]
                v = mu
                if v < lo[f, j]:
                    v = lo[f, j]
                if v > hi[f, j]:
                    v = hi[f, j]
                if v != mu:
                    clipped_values += 1
                    over = True
                q[f, j] = v
            if over:
                clipped_fingers += 1
        return clipped_values, clipped_fingers

    return step


class CompiledStep:
    """The compiled live step on the folded weights of a :class:`~.fast.FastStep`.

    The weights are copied into one flat float32 array and the recurrent state and scratch
    buffers live in another (one argument each: a call costs about a microsecond then, where a
    list of arrays per call cost about one microsecond per list).

    Args:
        fast: the FastStep (LSTM) whose folded weights are used (its buffers are not).
        config, hand: for the feature table (:func:`input_index`).
        lower, upper: ``(F, J)`` rad joint limits.
        uncertainty: whether the network has a variance head (outputs ``2 O``).
        source: the std source (``None``, ``"head"``, ``"spread"``, ``"total"``,
            ``"constant"``); var_unit ``(O,)`` rad^2 per normalised variance unit; scale
            ``(F, J)`` the calibration's factor on the std.

    :meth:`step` takes ``g (F,)`` counts and ``c (F, S)`` contacts and returns ``(q, std,
    clipped_values, clipped_fingers)``: ``q (F, J)`` and ``std (F, J)`` rad are buffers the next
    step overwrites (copy to keep).
    """

    def __init__(
        self,
        fast: Any,
        config: NetworkConfig,
        hand: Hand,
        lower: np.ndarray,
        upper: np.ndarray,
        uncertainty: bool,
        source: str | None,
        var_unit: np.ndarray,
        scale: np.ndarray | float,
    ) -> None:
        if source not in STD_SOURCES:
            raise ValueError(f"CompiledStep: unknown std source {source!r}")
        F, S, J = hand.n_fingers, hand.n_sensors, hand.n_joints
        K, B = fast.K, fast.B
        if (
            source in ("head", "total")
            and not uncertainty
            or (source in ("spread", "total") and K == 1)
        ):
            raise ValueError(f"std source {source!r} is not available for this network")
        self.F, self.S, self.K, self.B = F, S, K, B
        self._index = input_index(config, hand)
        if self._index.shape != fast.x_in.shape[1:]:
            raise ValueError(
                f"CompiledStep: feature table {self._index.shape} does not fit the network "
                f"input {fast.x_in.shape[1:]}"
            )
        params: list[np.ndarray] = []
        n_params = 0
        n_state = 0

        def put(a: np.ndarray) -> int:
            nonlocal n_params
            params.append(np.ascontiguousarray(a, np.float32).ravel())
            n_params += params[-1].size
            return n_params - params[-1].size

        def room(n: int) -> int:
            nonlocal n_state
            n_state += n
            return n_state - n

        plan: list[list[int]] = []
        for W, bias in zip(fast._W, fast._b, strict=True):  # (K, n_in, 4H), (K, 1, 4H)
            n_in, G = W.shape[1:]
            H = G // 4
            w_off, b_off = put(W), put(bias)
            plan.append([w_off, b_off, n_in, G, room(K * B * n_in), room(K * B * G),
                         room(K * B * H), room(K * B * H)])  # fmt: skip
        for hw, hb, _ in fast._head:
            w_off, b_off = put(hw), put(hb)
            plan.append([w_off, b_off, hw.shape[1], hw.shape[2], room(K * B * hw.shape[2]),
                         0, 0, 0])  # fmt: skip
        ow = fast._out_w
        w_off, b_off = put(ow), put(fast._out_b)
        plan.append([w_off, b_off, ow.shape[1], ow.shape[2], room(K * B * ow.shape[2]), 0, 0, 0])
        self._P = np.concatenate(params)
        self._Z = np.zeros(n_state, np.float32)
        self._plan = np.asarray(plan, dtype=np.int64)
        self._n_layers = len(fast._W)
        names = config.base_estimates
        self.base = np.zeros((len(names), F, J))  # (n_base, F, J) rad: write before each step
        residual = -1 if config.residual is None else names.index(config.residual)
        self._feat = np.zeros(F + F * S + B + F + 1)  # g_prev, cmax, poisoned rows, peak, first
        self._pool = np.zeros(2 * F + 2 * F * S + len(names) * F * J + 2)
        self._pool[-1] = 1.0
        n_out = int(ow.shape[2] // (2 if uncertainty else 1))
        self._meta = np.array(
            [self._n_layers, K, B, n_out, int(bool(uncertainty)), STD_SOURCES[source], residual],
            np.int64,
        )
        self._consts = np.concatenate(
            [np.broadcast_to(var_unit, (n_out,))]
            + [np.broadcast_to(a, (F, J)).ravel() for a in (scale, lower, upper)]
            + [np.array([config.cmax_retreat])]
        ).astype(np.float64)
        self._out = np.zeros((2, F, J))
        self.q, self.std = self._out[0], self._out[1]
        fn = _kernel()
        state = (self.base, self._feat, self._pool, self._index, self._P, self._Z, self._plan,
                 self._meta, self._consts, self._out)  # fmt: skip
        fn(np.zeros(F), np.zeros((F, S)), *state)  # compiles (or loads from the cache) now
        fn.disable_compile()  # never in the live loop: other input types are converted

        def call(g: np.ndarray, c: np.ndarray) -> tuple[int, int]:
            # float64 arrays (F,) and (F, S), as the live loop passes them, go straight in; any
            # other input is converted (the kernel compiles no other types: a compile would
            # stall the loop for a second)
            try:
                nv, nf = fn(g, c, *state)
            except TypeError:
                g = np.array(g, dtype=np.float64, order="C").reshape(F)
                c = np.array(c, dtype=np.float64, order="C").reshape(F, S)
                nv, nf = fn(g, c, *state)
            if nv < 0:
                raise ValueError(
                    f"stream step: expected g ({F},) and c ({F}, {S}), got {np.shape(g)} and "
                    f"{np.shape(c)}"
                )
            return nv, nf

        self.call = call  # (g, c) -> clip counts; q and std are written to self.q, self.std
        self.reset()

    def reset(self) -> None:
        """A new grasp: zero recurrent state, and ``dg = 0``, ``cmax = c`` at the next sample."""
        self._Z[:] = 0.0
        self._feat[:] = 0.0  # no row poisoned
        self._feat[-1] = 1.0

    def step(self, g: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
        """``g (F,)`` counts, ``c (F, S)`` in [0, 1] -> (q, std, clipped values, fingers)."""
        nv, nf = self.call(g, c)
        return self.q, self.std, nv, nf
