"""A trained network as an ONNX graph of one time step (what a ROS 2 node in C++ loads).

The graph takes one sample and the state, and returns the joint angles and the new state;
everything between (features, input normalisation, the recurrent layers of every ensemble
member, the head, the ensemble mean, output normalisation, the clamp to the joint limits) is
inside, so a consumer needs ONNX Runtime and nothing else:

==================  =========  ==========================================================
input               shape      meaning
==================  =========  ==========================================================
``g``               (F,)       motor positions, register counts
``c``               (F, S)     contact readings in [0, 1]
``started_in``      (1,)       0 at the first sample of a grasp, else 1 (with dg or cmax)
``g_prev_in``       (F,)       the previous sample's g (with the ``dg`` feature)
``cmax_in``         (F, S)     the running maximum of c this closing (with the ``cmax`` feature)
``peak_in``         (F,)       the motor's highest position this closing (with ``cmax`` and a
                               ``cmax_retreat_counts``; see :func:`.features.contact_max`)
``h_in_L``          (K, B, H)  hidden state of recurrent layer L, every member
``c_in_L``          (K, B, H)  cell state of LSTM layer L
==================  =========  ==========================================================

Outputs: ``q (F, J)`` rad, inside the hand's joint limits; ``clamped (F, J)`` bool, where the
network's estimate was outside them; ``q_std (F, J)`` rad with an uncertainty head (the std
``predict_with_std`` gives: its calibrated source and scale; the metadata's ``q_std`` says
which, and how many stds wide the 68 % and 95 % intervals are); and every
state input's successor (``started_out``, ``g_prev_out``, ``cmax_out``, ``peak_out``,
``h_out_L``, ``c_out_L``), to be fed back at the next sample. A new grasp starts from all-zero
state (the metadata lists the state pairs and their shapes). All tensors are float32.

The graph is built with :mod:`onnx.helper` from the same stacked weights as the NumPy step
(:mod:`.step`), in opset :data:`OPSET`, and carries ``metadata_props``: the hand, the channel
and joint names, the sample rate, the gripstate version, the opset and the resolved config.
Networks that read another estimator (``openloop``/``analytical`` features or a residual) are
refused: that estimator's hybrid state machine is not part of the graph.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.estimators.networks.step import StepWeights, step_weights
from gripstate.provenance import json_default, versions

__all__ = [
    "OPSET",
    "EXPORT_FORMAT",
    "ExportError",
    "exportable",
    "onnx_model",
    "export_onnx",
    "state_spec",
]

OPSET = 17  # ONNX Runtime >= 1.12 and TensorRT >= 8.5 read it
EXPORT_FORMAT = "gripstate-onnx-step"
# 2: the state pair peak_in/peak_out with cmax (cmax starts over on a retreat of the motor)
EXPORT_FORMAT_VERSION = 2


class ExportError(ValueError):
    """The network cannot be written as an ONNX step graph (the message says why)."""


def exportable(est: Any) -> str | None:
    """None if ``est`` can be exported, else the reason."""
    cfg = est.config
    if cfg.base_estimates:
        return (
            f"network {est.name!r} reads the {' and '.join(cfg.base_estimates)} estimate "
            "(feature or residual); the ONNX step graph holds only the network, features "
            "g, c, dg and cmax"
        )
    return None


def state_spec(est: Any) -> list[dict[str, Any]]:
    """The state pairs of the graph: ``{"input", "output", "shape"}``, all zero at a grasp's
    first sample."""
    cfg, hand = est.config, est.hand
    F, S = hand.n_fingers, hand.n_sensors
    B = 1 if cfg.layout == "hand" else F
    out: list[tuple[str, str, list[int]]] = []
    if "dg" in cfg.features or "cmax" in cfg.features:
        out.append(("started_in", "started_out", [1]))
    if "dg" in cfg.features:
        out.append(("g_prev_in", "g_prev_out", [F]))
    if "cmax" in cfg.features:
        out.append(("cmax_in", "cmax_out", [F, S]))
        if cfg.cmax_retreat_counts is not None:  # else the running maximum since the start
            out.append(("peak_in", "peak_out", [F]))
    for layer in range(cfg.layers):
        shape = [cfg.ensemble, B, cfg.hidden]
        out.append((f"h_in_{layer}", f"h_out_{layer}", shape))
        if cfg.cell == "lstm":
            out.append((f"c_in_{layer}", f"c_out_{layer}", shape))
    return [{"input": i, "output": o, "shape": s} for i, o, s in out]


class _Graph:
    """A tiny builder over onnx.helper: unique names, float32 constants."""

    def __init__(self, opset: int) -> None:
        from onnx import helper

        self.helper = helper
        self.opset = opset
        self.nodes: list[Any] = []
        self.inits: list[Any] = []
        self._n = 0

    def name(self, stem: str) -> str:
        self._n += 1
        return f"{stem}_{self._n}"

    def const(self, value: Any, stem: str = "const", dtype: Any = np.float32) -> str:
        from onnx import numpy_helper

        name = self.name(stem)
        self.inits.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def op(self, op_type: str, *inputs: str, out: str | None = None, n_out: int = 1, **attrs):
        outs = [out] if out is not None else [self.name(op_type.lower()) for _ in range(n_out)]
        self.nodes.append(
            self.helper.make_node(op_type, list(inputs), outs, name=self.name(op_type), **attrs)
        )
        return outs[0] if n_out == 1 else outs

    def mean0(self, x: str) -> str:
        """Mean over axis 0 (the ensemble members), dropping it; axes became an input in 18."""
        if self.opset >= 18:
            return self.op("ReduceMean", x, self.const([0], "axes", np.int64), keepdims=0)
        return self.op("ReduceMean", x, axes=[0], keepdims=0)


def _features(gr: _Graph, est: Any) -> str:
    """Per-finger features (F, D) from g, c and the feature state; writes the state outputs."""
    cfg = est.config
    axis1 = gr.const([1], "axis1", np.int64)
    g2 = gr.op("Unsqueeze", "g", axis1)  # (F, 1)
    parts: list[str] = []
    started = None
    if "dg" in cfg.features or "cmax" in cfg.features:
        started = gr.op("Cast", "started_in", to=9)  # bool (1,)
        gr.op("Identity", gr.const([1.0], "one"), out="started_out")
    for f in cfg.features:
        if f == "g":
            parts.append(g2)
        elif f == "c":
            parts.append("c")
        elif f == "dg":
            dg = gr.op("Mul", gr.op("Sub", "g", "g_prev_in"), "started_in")  # 0 at the start
            gr.op("Identity", "g", out="g_prev_out")
            parts.append(gr.op("Unsqueeze", dg, axis1))
        elif f == "cmax" and cfg.cmax_retreat_counts is None:  # since the grasp began
            cmax = gr.op("Where", started, gr.op("Max", "cmax_in", "c"), "c", out="cmax_out")
            parts.append(cmax)
        elif f == "cmax":  # features.contact_max: start over at a grasp's start or a retreat
            retreat = gr.const([cfg.cmax_retreat_counts], "retreat")
            back = gr.op("Less", "g", gr.op("Sub", "peak_in", retreat))  # (F,) bool
            start = gr.op("Or", gr.op("Not", started), back)
            gr.op("Where", start, "g", gr.op("Max", "peak_in", "g"), out="peak_out")
            start2 = gr.op("Unsqueeze", start, axis1)  # (F, 1)
            cmax = gr.op("Where", start2, "c", gr.op("Max", "cmax_in", "c"), out="cmax_out")
            parts.append(cmax)
    return gr.op("Concat", *parts, axis=1)  # (F, D)


def _network_input(gr: _Graph, est: Any, feats: str) -> str:
    """(F, D) -> (B, D_in), the one-sample form of ``to_network``."""
    layout, F = est.config.layout, est.hand.n_fingers
    if layout == "finger":
        return feats
    wide = gr.op("Reshape", feats, gr.const([1, -1], "shape", np.int64))  # (1, F D)
    if layout == "hand":
        return wide
    d = len(est.norm.x_names)
    width = (d - F) // (F + 1) * F
    tiled = gr.op("Expand", wide, gr.const([F, width], "shape", np.int64))  # (F, F D)
    return gr.op("Concat", feats, tiled, gr.const(np.eye(F), "finger_id"), axis=1)


def _recurrent(gr: _Graph, w: StepWeights, x: str) -> str:
    """The recurrent layers of every member: x (B, D_in) -> h (K, B, H); state in/out."""
    H = w.hidden
    split4 = gr.const([H] * (4 if w.cell == "lstm" else 3), "split", np.int64)
    h_in = x
    for layer in range(w.layers):
        wi = gr.const(w.w_ih[layer], f"w_ih_{layer}")
        wh = gr.const(w.w_hh[layer], f"w_hh_{layer}")
        bi = gr.const(w.b_ih[layer], f"b_ih_{layer}")
        if w.cell == "lstm":
            z = gr.op(
                "Add",
                gr.op("Add", gr.op("MatMul", h_in, wi), gr.op("MatMul", f"h_in_{layer}", wh)),
                bi,
            )  # (K, B, 4 H)
            i, f, g, o = gr.op("Split", z, split4, axis=-1, n_out=4)
            c = gr.op(
                "Add",
                gr.op("Mul", gr.op("Sigmoid", f), f"c_in_{layer}"),
                gr.op("Mul", gr.op("Sigmoid", i), gr.op("Tanh", g)),
                out=f"c_out_{layer}",
            )
            h = gr.op("Mul", gr.op("Sigmoid", o), gr.op("Tanh", c), out=f"h_out_{layer}")
        else:
            bh = gr.const(w.b_hh[layer], f"b_hh_{layer}")
            gi = gr.op("Add", gr.op("MatMul", h_in, wi), bi)  # (K, B, 3 H)
            gh = gr.op("Add", gr.op("MatMul", f"h_in_{layer}", wh), bh)
            ir, iz, i_n = gr.op("Split", gi, split4, axis=-1, n_out=3)
            hr, hz, h_n = gr.op("Split", gh, split4, axis=-1, n_out=3)
            r = gr.op("Sigmoid", gr.op("Add", ir, hr))
            zg = gr.op("Sigmoid", gr.op("Add", iz, hz))
            n = gr.op("Tanh", gr.op("Add", i_n, gr.op("Mul", r, h_n)))
            h = gr.op(
                "Add",
                n,
                gr.op("Mul", zg, gr.op("Sub", f"h_in_{layer}", n)),
                out=f"h_out_{layer}",
            )
        h_in = h
    return h_in


def onnx_model(est: Any, sample_rate_hz: float | None = None, opset: int = OPSET) -> Any:
    """The ONNX step graph of a :class:`~.estimator.NetworkEstimator` (an ``onnx.ModelProto``).

    Args:
        est: the trained estimator (its weights are read once, as float32).
        sample_rate_hz: the rate the network was trained at; default the run's record.
        opset: the ONNX opset (default :data:`OPSET`).
    Raises:
        ExportError: the network reads another estimator (see :func:`exportable`).
    """
    import onnx
    from onnx import TensorProto, helper

    why = exportable(est)
    if why is not None:
        raise ExportError(why)
    hand, norm = est.hand, est.norm
    F, S, J = hand.n_fingers, hand.n_sensors, hand.n_joints
    w = step_weights(est.model).astype(np.float32)
    gr = _Graph(opset)

    def affine(x: str, weight: np.ndarray, bias: np.ndarray, stem: str) -> str:
        return gr.op(
            "Add", gr.op("MatMul", x, gr.const(weight, f"{stem}_w")), gr.const(bias, f"{stem}_b")
        )

    feats = _features(gr, est)
    x = _network_input(gr, est, feats)  # (B, D_in)
    xn = gr.op("Sub", x, gr.const(norm.x_mean, "x_mean"))
    xn = gr.op("Div", xn, gr.const(norm.x_std, "x_std"))
    h = _recurrent(gr, w, xn)  # (K, B, H)
    for k, (hw, hb) in enumerate(w.head):
        h = gr.op("Relu", affine(h, hw, hb, f"head_{k}"))
    y = affine(h, w.out_w, w.out_b, "out")  # (K, B, O) or (K, B, 2 O)
    logvar = None
    if w.uncertainty:
        halves = gr.const([w.n_out, w.n_out], "split", np.int64)
        y, logvar = gr.op("Split", y, halves, axis=-1, n_out=2)
        logvar = gr.op("Clip", logvar, gr.const(-12.0, "lo"), gr.const(8.0, "hi"))
    mu = gr.mean0(y)  # (B, O)
    y_std = gr.const(norm.y_std, "y_std")
    fj = gr.const([F, J], "shape", np.int64)
    raw = gr.op("Add", gr.op("Mul", mu, y_std), gr.const(norm.y_mean, "y_mean"))  # (B, O)
    raw = gr.op("Reshape", raw, fj)  # (F, J)
    lo = gr.const(np.asarray(hand.lower_rad()), "lower_rad")
    hi = gr.const(np.asarray(hand.upper_rad()), "upper_rad")
    gr.op("Min", gr.op("Max", raw, lo), hi, out="q")
    gr.op("Or", gr.op("Less", raw, lo), gr.op("Greater", raw, hi), out="clamped")
    if logvar is not None:  # q_std: the std predict_with_std gives (its source, calibrated)
        src = est.std_source
        cal = est.calibration
        if src == "constant":  # one std per joint, rad: the calibration's scale
            gr.op("Identity", gr.const(np.asarray(cal.scale), "std_constant"), out="q_std")
        else:
            # (B, O) normalised variances: only the nodes the source needs
            def head() -> str:
                return gr.mean0(gr.op("Exp", logvar))

            def spread() -> str:
                dev = gr.op("Sub", y, mu)
                return gr.mean0(gr.op("Mul", dev, dev))

            var = {"head": head, "spread": spread}.get(
                src, lambda: gr.op("Add", head(), spread())
            )()
            std = gr.op("Reshape", gr.op("Mul", gr.op("Sqrt", var), y_std), fj)  # (F, J) rad
            if cal is None:
                gr.op("Identity", std, out="q_std")
            else:
                gr.op("Mul", std, gr.const(np.asarray(cal.scale), "std_scale"), out="q_std")

    f32 = TensorProto.FLOAT
    spec = state_spec(est)
    inputs = [
        helper.make_tensor_value_info("g", f32, [F]),
        helper.make_tensor_value_info("c", f32, [F, S]),
    ] + [helper.make_tensor_value_info(s["input"], f32, s["shape"]) for s in spec]
    outputs = [
        helper.make_tensor_value_info("q", f32, [F, J]),
        helper.make_tensor_value_info("clamped", TensorProto.BOOL, [F, J]),
    ]
    if logvar is not None:
        outputs.append(helper.make_tensor_value_info("q_std", f32, [F, J]))
    outputs += [helper.make_tensor_value_info(s["output"], f32, s["shape"]) for s in spec]
    graph = helper.make_graph(gr.nodes, f"gripstate_{est.name}_step", inputs, outputs, gr.inits)
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", opset)],
        producer_name="gripstate",
        producer_version=versions(("gripstate",))["gripstate"],
        doc_string=(
            f"gripstate network {est.name!r}: one time step of {hand.name}; feed every *_out "
            "back as *_in, all zeros at a grasp's first sample"
        ),
    )
    # the oldest IR that holds the opset, so that older runtimes read the file
    model.ir_version = min(model.ir_version, {17: 8, 18: 8, 19: 9, 20: 9}.get(opset, 10))
    meta = _metadata(est, spec, sample_rate_hz, opset)
    onnx.helper.set_model_props(model, meta)
    onnx.checker.check_model(model, full_check=True)
    return model


def _std_meta(est: Any) -> dict[str, Any] | None:
    """What ``q_std`` is: its source, whether calibrated, and the intervals' tail shape with
    the half-widths of the 68 % and 95 % intervals in stds (None without ``q_std``)."""
    if not getattr(est.config, "uncertainty", False):
        return None
    from .uncertainty import interval_half_width

    cal = est.calibration
    nu = None if cal is None else cal.nu
    return {
        "source": est.std_source,
        "calibrated": cal is not None,
        "nu": nu,  # Student-t degrees of freedom of the errors; null: Gaussian
        "interval_half_width_in_std": {
            f"{p:g}": float(interval_half_width(p, nu)) for p in (0.6827, 0.95)
        },
    }


def _metadata(est: Any, spec: list[dict], rate: float | None, opset: int) -> dict[str, str]:
    hand = est.hand
    training = est.info.get("training") or {}
    if rate is None:
        rate = training.get("sensor_rate_hz")
    j = lambda o: json.dumps(o, default=json_default)  # noqa: E731
    return {
        "format": EXPORT_FORMAT,
        "format_version": str(EXPORT_FORMAT_VERSION),
        "name": est.name,
        "hand": j(hand.to_dict()),
        "fingers": j(list(hand.finger_names)),
        "g_channels": j(hand.g_columns),
        "c_channels": j(hand.c_columns),
        "joints": j(hand.q_columns),
        "network_inputs": j(list(est.norm.x_names)),
        "units": j({"g": "counts", "c": "normalised [0, 1]", "q": "rad", "q_std": "rad"}),
        "joint_limits_rad": j({"lower": hand.lower_rad(), "upper": hand.upper_rad()}),
        "clamp": "q is the network's estimate clipped to [lower, upper]; clamped marks where",
        "q_std": j(_std_meta(est)),
        "state": j(spec),
        "sample_rate_hz": "unknown" if rate is None else str(float(rate)),
        "gripstate_version": versions(("gripstate",))["gripstate"],
        "opset": str(opset),
        "config": j({"network": est.config.to_dict(), "training": training.get("config")}),
        "versions": j(versions(("gripstate", "numpy", "torch", "onnx"))),
    }


def export_onnx(
    est: Any,
    path: str | os.PathLike[str],
    sample_rate_hz: float | None = None,
    opset: int = OPSET,
) -> Path:
    """Write the step graph of ``est`` to ``path`` (atomic: a temp file, then rename)."""
    from gripstate.dataset.io import atomic_output

    model = onnx_model(est, sample_rate_hz, opset)
    path = Path(path)
    data = model.SerializeToString()
    with atomic_output(path) as tmp:
        Path(tmp).write_bytes(data)
    return path
