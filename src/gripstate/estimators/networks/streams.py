"""Live forms of a trained network: one sample in, the joint angles out, three backends.

``NetworkEstimator.stream(backend)`` returns one of:

* ``"numba"`` (:class:`NumbaStream`): the whole sample as one compiled call
  (:mod:`.compiled`), on the calling thread, without torch; an LSTM network (every preset
  and the shipped pretrained one), and the ``fast`` extra (Numba).
* ``"numpy"`` (:class:`NumpyStream`): the step of :mod:`.step` in NumPy on the calling thread;
  the weights are pulled from the torch module once, the ensemble members run as one batched
  matmul per layer, and the step never calls torch, so torch's thread pool (and whatever
  ``torch.set_num_threads`` a training job left behind) cannot reach the live loop.
* ``"onnxruntime"`` (:class:`OnnxStream`): the exported step graph (:mod:`.export`) in an ONNX
  Runtime session with one intra-op and one inter-op thread; needs the ``onnx`` extra and a
  network without base-estimate features.
* ``"torch"`` (:class:`TorchStream`): the torch module itself, eager, one step per call; kept
  for the benchmark and as the reference the other two are tested against.
* ``"auto"`` (the default): Numba where it applies and is installed, the fastest at these
  sizes on a CPU (``benchmarks/bench_stream.py``), else NumPy, which needs no optional
  dependency.

All three clip the estimate to the hand's joint limits and count what they clip
(``samples``, ``clamped_samples`` = finger samples with at least one value clipped,
``clamped_values``), cumulative since the stream was made (``reset`` starts a new grasp but
keeps the counts). With an uncertainty head, ``last_std (F, J)`` rad is the predicted standard
deviation of the last step.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gripstate.estimators.base import Stream
from gripstate.estimators.networks.compiled import CompiledStep, numba_available
from gripstate.estimators.networks.fast import FastInput, FastStep
from gripstate.estimators.networks.features import FeatureStream, base_estimator
from gripstate.estimators.networks.model import to_network
from gripstate.estimators.networks.step import (
    hand_input,
    initial_state,
    network_step,
)
from gripstate.estimators.networks.uncertainty import raw_variance

__all__ = [
    "STREAM_BACKENDS",
    "auto_backend",
    "make_stream",
    "NumbaStream",
    "NumpyStream",
    "OnnxStream",
    "TorchStream",
    "onnxruntime_available",
]

STREAM_BACKENDS = ("auto", "numba", "numpy", "onnxruntime", "torch")


def onnxruntime_available() -> bool:
    """Whether ONNX Runtime and onnx (the ``onnx`` extra) can be imported."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def auto_backend(est: Any) -> str:
    """What ``"auto"`` means for ``est``: ``"numba"`` for an LSTM where Numba imports, else
    ``"numpy"``."""
    return "numba" if est.config.cell == "lstm" and numba_available() else "numpy"


def make_stream(est: Any, backend: str = "auto") -> Stream:
    """A live stream of ``est`` (a ``NetworkEstimator``) on ``backend``."""
    if backend not in STREAM_BACKENDS:
        raise ValueError(f"stream backend: expected one of {STREAM_BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = auto_backend(est)
    if backend == "numba":
        if not numba_available():
            raise ValueError("stream backend 'numba' needs numba (pip install 'gripstate[fast]')")
        if est.config.cell != "lstm":
            raise ValueError(
                f"stream backend 'numba': only an LSTM network, not a {est.config.cell}; use "
                "backend 'numpy'"
            )
        return NumbaStream(est)
    if backend == "numpy":
        return NumpyStream(est)
    if backend == "torch":
        return TorchStream(est)
    if not onnxruntime_available():
        raise ValueError(
            "stream backend 'onnxruntime' needs onnx and onnxruntime (pip install "
            "'gripstate[onnx]')"
        )
    return OnnxStream(est)


class _LiveNetwork(Stream):
    """Shared by the backends: the clamp to the joint limits and its counts."""

    backend = "?"

    def __init__(self, est: Any) -> None:
        self.est = est
        self.F, self.J = est.hand.n_fingers, est.hand.n_joints
        self._lo, self._hi = est.lower_rad, est.upper_rad
        self.samples = 0
        self.clamped_samples = 0
        self.clamped_values = 0
        self.last_std: np.ndarray | None = None

    def _count(self, over: np.ndarray) -> None:
        self.clamped_values += int(over.sum())
        self.clamped_samples += int(over.any(-1).sum())

    def _finish(self, raw: np.ndarray) -> np.ndarray:
        """Clip ``raw (F, J)`` rad to the limits and count; returns the published angles."""
        self.samples += 1
        q = np.minimum(np.maximum(raw, self._lo), self._hi)
        over = q != raw
        if over.any():
            self._count(over)
        return q


class NumpyStream(_LiveNetwork):
    """The NumPy step (float32 network, float64 features and normalisation, as torch's
    stream), on the calling thread, without torch."""

    backend = "numpy"

    def __init__(self, est: Any) -> None:
        super().__init__(est)
        cfg = est.config
        w64 = est.step_weights()
        self.w = w64.astype(np.float32)  # float32 like torch: 2-6x faster
        self.layout, self.residual = cfg.layout, cfg.residual
        self.rows = 1 if cfg.layout == "hand" else self.F
        self._eye = np.eye(self.F)
        n = est.norm
        self._x_mean, self._x_std = n.x_mean, n.x_std
        self._y_mean, self._y_std = n.y_mean, n.y_std
        # the laid-out forms of .fast where they apply (an LSTM: every preset; features without
        # base estimates), else the reference step of .step and FeatureStream
        self._fast: FastStep | None = None
        slot = None
        if cfg.cell == "lstm":
            self._fast = FastStep(w64, self.rows, n.x_mean, n.x_std, n.y_mean, n.y_std)
            slot = self._fast.x_in[0]  # (B, D_in) float32: the features go straight in
        self._fast_in = None if cfg.base_estimates else FastInput(cfg, est.hand, out=slot)
        self.features = FeatureStream(cfg, est.hand) if cfg.base_estimates else None
        # the std: the calibrated source (else total/head/spread), variances in rad^2 (1 for
        # a constant), times the per-joint scale fitted on validation grasps; fixed per stream
        self._src = est.std_source
        self._var_unit = n.y_std**2  # (O,) normalised -> rad^2
        self._std_scale = 1.0 if est.calibration is None else est.calibration.scale  # (F, J)
        self.reset()

    def reset(self) -> None:
        if self.features is not None:
            self.features.reset()
        if self._fast_in is not None:
            self._fast_in.reset()
        if self._fast is not None:
            self._fast.reset()
        else:
            self._state = initial_state(self.w, self.rows)
        self.last_std = None

    def step(self, g: np.ndarray, c: np.ndarray) -> np.ndarray:
        base: dict[str, np.ndarray] = {}
        fast = self._fast
        if self._fast_in is not None:
            x = self._fast_in.step(g, c)  # (B, D_in) raw, in the fast step's slot if there is one
        else:
            feats, base = self.features.step(g, c)  # (F, D)
            x = hand_input(feats, self.layout, self._eye)  # (B, D_in)
            if fast is not None:
                fast.x_in[0] = x
        F, J = self.F, self.J
        n_out = self.w.n_out
        if fast is not None:
            y = fast.step()  # (K, B, O) rad, or (K, B, 2 O) with the log-variance; a buffer
            mean, logvar = y, None
            if self.w.uncertainty:
                mean, logvar = y[..., :n_out], np.minimum(np.maximum(y[..., n_out:], -12.0), 8.0)
        else:  # the reference step (the GRU), its normalised outputs brought to rad
            xn = ((x - self._x_mean) / self._x_std).astype(np.float32)
            mean_n, logvar, self._state = network_step(self.w, xn, self._state)  # (K, B, O)
            mean = mean_n * self._y_std + self._y_mean
        K = mean.shape[0]
        mu = mean[0] if K == 1 else np.add.reduce(mean, 0) * (1.0 / K)  # (B, O) rad
        q = mu.reshape(F, J)
        src = self._src
        if src is not None:  # variance (rad^2): mean head variance, spread of the members
            head = None
            if logvar is not None:
                head = np.add.reduce(np.exp(logvar), 0) * (1.0 / K) * self._var_unit
            spread = None
            if K > 1:
                d = mean - mu
                d *= d
                spread = np.add.reduce(d, 0) * (1.0 / K)  # (B, O) = mean.var(0)
            var = raw_variance(src, head, spread, mu.shape)
            self.last_std = np.sqrt(var).reshape(F, J) * self._std_scale
        if self.residual is not None:
            q = q + base[self.residual]
        return self._finish(q)


class NumbaStream(_LiveNetwork):
    """The compiled step (:mod:`.compiled`): one call per sample, float32 network, float64
    features, on the calling thread, without torch. For an LSTM network; its base estimates
    (e.g. the analytical model's angles) come from their own streams, stepped first. Compiles
    (or loads from Numba's cache) when made."""

    backend = "numba"

    def __init__(self, est: Any) -> None:
        super().__init__(est)
        cfg = est.config
        n = est.norm
        fast = FastStep(est.step_weights(), 1 if cfg.layout == "hand" else self.F,
                        n.x_mean, n.x_std, n.y_mean, n.y_std)  # fmt: skip
        self._std_on = est.std_source is not None
        self._step = CompiledStep(
            fast,
            cfg,
            est.hand,
            self._lo,
            self._hi,
            uncertainty=cfg.uncertainty,
            source=est.std_source,
            var_unit=n.y_std**2,
            scale=1.0 if est.calibration is None else est.calibration.scale,
        )
        self._call = self._step.call
        self._q, self._std = self._step.q, self._step.std
        self._base = [base_estimator(n, cfg, est.hand).stream() for n in cfg.base_estimates]
        self._base_out = self._step.base  # (n_base, F, J)
        self._shape_c = (self.F, est.hand.n_sensors)
        self.reset()

    def reset(self) -> None:
        self._step.reset()
        for s in self._base:
            s.reset()
        self.last_std = None

    def step(self, g: np.ndarray, c: np.ndarray) -> np.ndarray:
        if self._base:
            g = np.asarray(g, dtype=np.float64).reshape(self.F)
            c = np.asarray(c, dtype=np.float64).reshape(self._shape_c)
            for k, s in enumerate(self._base):
                self._base_out[k] = s.step(g, c)
        nv, nf = self._call(g, c)  # writes self._q, self._std (buffers)
        self.samples += 1
        if nv:
            self.clamped_values += nv
            self.clamped_samples += nf
        if self._std_on:
            self.last_std = self._std.copy()
        return self._q.copy()


class OnnxStream(_LiveNetwork):
    """The exported ONNX step graph in ONNX Runtime, one thread; float32."""

    backend = "onnxruntime"

    def __init__(self, est: Any, model_bytes: bytes | None = None) -> None:
        import onnxruntime as ort

        from gripstate.estimators.networks.export import onnx_model, state_spec

        super().__init__(est)
        if model_bytes is None:
            model_bytes = onnx_model(est).SerializeToString()
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.log_severity_level = 3
        self.session = ort.InferenceSession(model_bytes, opts, providers=["CPUExecutionProvider"])
        self._spec = state_spec(est)
        self._outputs = ["q", "clamped"] + (["q_std"] if est.config.uncertainty else [])
        self._outputs += [s["output"] for s in self._spec]
        self._n_head = len(self._outputs) - len(self._spec)
        self._shape_c = (self.F, est.hand.n_sensors)
        # the graph's q_std is the head + spread variance ("total"; the head alone for one
        # member): the live std only when that is the source the run folder calibrated
        # (a calibrated constant needs no graph output; other sources are not in the graph)
        graph_source = {"total", "head"} if est.config.ensemble == 1 else {"total"}
        src = est.std_source
        self._std_mode = (
            "graph"
            if est.config.uncertainty and src in graph_source
            else "constant"
            if src == "constant" and est.calibration is not None
            else None
        )
        if self._std_mode == "constant":
            self._constant_std = np.ones((self.F, self.J)) * est.calibration.scale
        self.reset()

    def reset(self) -> None:
        self._feed = {s["input"]: np.zeros(s["shape"], np.float32) for s in self._spec}
        self.last_std = None

    def step(self, g: np.ndarray, c: np.ndarray) -> np.ndarray:
        feed = self._feed
        feed["g"] = np.asarray(g, dtype=np.float32).reshape(self.F)
        feed["c"] = np.asarray(c, dtype=np.float32).reshape(self._shape_c)
        out = self.session.run(self._outputs, feed)
        for s, v in zip(self._spec, out[self._n_head :], strict=True):
            feed[s["input"]] = v
        if self._std_mode == "graph":
            cal = self.est.calibration
            std = out[2].astype(np.float64)
            self.last_std = std if cal is None else std * cal.scale
        elif self._std_mode == "constant":  # a calibrated constant: 1 rad x the scale
            self.last_std = self._constant_std
        self.samples += 1
        if out[1].any():
            self._count(out[1])
        return out[0].astype(np.float64)


class TorchStream(_LiveNetwork):
    """The torch module, eager, one time step per call (the reference for the others)."""

    backend = "torch"

    def __init__(self, est: Any) -> None:
        super().__init__(est)
        self.features = FeatureStream(est.config, est.hand)
        self.reset()

    def reset(self) -> None:
        self.features.reset()
        self._state: Any = None
        self.last_std = None

    def step(self, g: np.ndarray, c: np.ndarray) -> np.ndarray:

        from gripstate.estimators.networks.model import from_network

        est = self.est
        feats, base = self.features.step(g, c)  # (F, D)
        x = to_network(feats[None, None], est.config.layout)  # (B, 1, D_in)
        y, stds, self._state = est._moments(x, self._state)  # (B, 1, O) rad, per source
        q = from_network(y, est.config.layout, self.F)[0, 0]  # (F, J)
        if est.config.residual is not None:
            q = q + base[est.config.residual]
        std = est._calibrated(stds, self.F)  # (B, 1, F, J) rad or None
        self.last_std = None if std is None else std[0, 0]
        return self._finish(q)
