"""NetworkEstimator: a trained recurrent network behind the common Estimator interface."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from gripstate.dataset.sequences import SequenceBatch
from gripstate.estimators.base import LEARNED_KINDS, Estimator, Stream, mask_padding
from gripstate.estimators.networks.config import NetworkConfig
from gripstate.estimators.networks.features import (
    base_predictions,
    batch_features,
    feature_names,
)
from gripstate.estimators.networks.model import (
    Normalisation,
    RecurrentNet,
    from_network,
    io_sizes,
    target_layout,
    to_network,
)
from gripstate.estimators.networks.uncertainty import (
    Calibration,
    available_sources,
    member_moments,
    raw_variance,
)
from gripstate.hand import Hand

__all__ = ["NetworkEstimator", "network_arrays", "input_names", "clamp_to_limits"]


def clamp_to_limits(
    q: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Clip joint angles ``q (..., F, J)`` rad to the hand's limits ``lower``/``upper (F, J)``.

    Returns the clipped angles and a bool mask ``(..., F, J)`` of the values that were
    outside (NaN stays NaN and is not counted).
    """
    over = (q < lower) | (q > upper)
    return np.clip(q, lower, upper), over


def input_names(config: NetworkConfig, hand: Hand) -> list[str]:
    """Names of the D_in network input channels (``"A:g"``, ... in the hand layout)."""
    per = feature_names(config, hand)
    if config.layout == "finger":
        return per
    hand_wide = [f"{f}:{n}" for f in hand.finger_names for n in per]
    if config.layout == "shared":
        return per + hand_wide + [f"is:{f}" for f in hand.finger_names]
    return hand_wide


def network_arrays(
    batch: SequenceBatch, config: NetworkConfig, hand: Hand
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Network inputs and targets of a batch, before normalisation.

    Returns:
        x: (B, T, D_in) inputs, finite.
        y: (B, T, O) targets in rad (the correction to the base estimate with ``residual``),
            NaN where there is no ground truth (missing or padding).
        valid: (B, T) bool, inside the sequence.
        base: base estimates ``name -> (N, T, F, J)``.
    """
    F = batch.g.shape[2]
    base = base_predictions(batch, config, hand)
    x = to_network(batch_features(batch, config, hand, base), config.layout)
    q = np.where(batch.mask, batch.q, np.nan)  # (N, T, F, J)
    if config.residual is not None:
        q = q - base[config.residual]
    y = to_network(q, target_layout(config.layout))
    valid = batch.valid
    if target_layout(config.layout) == "finger":
        valid = np.repeat(valid, F, axis=0)
    return x, y, valid, base


class NetworkEstimator(Estimator):
    """A recurrent network with its input normalisation (see :mod:`.model` for layouts).

    Attributes:
        config: the architecture.
        hand: the hand it was trained for.
        model: the torch module (eval mode, CPU float32).
        norm: input and output normalisation.
        info: what the run folder says about it (name, training, versions); JSON-able.
        lower_rad, upper_rad: ``(F, J)`` joint limits of the hand; every output (``predict``,
            each ``stream`` backend, the ONNX graph) is clipped to them.
        last_clamped: what the last ``predict`` clipped: ``values`` (joint values outside the
            limits), ``samples`` (finger samples with at least one such value) and the totals
            they are out of (``of_values``, ``of_samples``).
    """

    def __init__(
        self,
        config: NetworkConfig,
        hand: Hand,
        model: RecurrentNet,
        norm: Normalisation,
        info: dict[str, Any] | None = None,
    ) -> None:
        self.config = config
        self.hand = hand
        self.model = model.eval()
        self.norm = norm
        self.info = dict(info or {})
        #: std source and per-joint scale fitted on validation grasps (calibration.json)
        self.calibration: Calibration | None = None
        self.name = str(self.info.get("name", f"network-{config.layout}"))
        self.lower_rad = np.asarray(hand.lower_rad(), dtype=np.float64)  # (F, J)
        self.upper_rad = np.asarray(hand.upper_rad(), dtype=np.float64)
        self.last_clamped: dict[str, int] = {}
        recorded = ((self.info.get("training") or {}).get("config") or {}).get("kind")
        self.kind = recorded if recorded in LEARNED_KINDS else "learned"
        d_finger = len(feature_names(config, hand))
        n_in, n_out = io_sizes(config, hand.n_fingers, d_finger, hand.n_joints)
        if (model.n_in, model.n_out) != (n_in, n_out):
            raise ValueError(
                f"network sizes ({model.n_in} in, {model.n_out} out) do not match the hand "
                f"{hand.name!r} and features ({n_in} in, {n_out} out)"
            )

    @classmethod
    def build(
        cls, config: NetworkConfig, hand: Hand, norm: Normalisation, seed: int = 0
    ) -> NetworkEstimator:
        """A fresh (untrained) estimator with seeded weights."""
        d_finger = len(feature_names(config, hand))
        n_in, n_out = io_sizes(config, hand.n_fingers, d_finger, hand.n_joints)
        torch.manual_seed(seed)
        return cls(config, hand, RecurrentNet(config, n_in, n_out), norm)

    @classmethod
    def fitted_to(
        cls, config: NetworkConfig, hand: Hand, batch: SequenceBatch, seed: int = 0
    ) -> NetworkEstimator:
        """An untrained estimator with seeded weights and its normalisation fitted to
        ``batch`` (its inputs, and its ``q`` where there is any; without, targets of 0): a
        network of the right shape for timing or testing a live step without training one."""
        x, y, valid, _ = network_arrays(batch, config, hand)
        if not np.isfinite(y[valid]).any():  # no ground truth: targets of 0 size the output
            y = np.zeros_like(y)
        norm = Normalisation.fit(x, valid, y, input_names(config, hand))
        return cls.build(config, hand, norm, seed=seed)

    @property
    def std_sources(self) -> tuple[str, ...]:
        """The std sources this network has (see :mod:`.uncertainty`)."""
        return available_sources(self.config.uncertainty, self.config.ensemble)

    @property
    def std_source(self) -> str | None:
        """The source ``predict_with_std`` uses: the calibrated one, else the variance of
        head + spread where they exist (None: no input-dependent std and no calibration)."""
        if self.calibration is not None:
            return self.calibration.source
        for s in ("total", "head", "spread"):
            if s in self.std_sources:
                return s
        return None

    def _moments(
        self, x: np.ndarray, state: Any = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray], Any]:
        """x (B, T, D_in) raw -> mean (B, T, O) rad, raw std per source (B, T, O) (rad; 1 for
        ``"constant"``), new recurrent state."""
        p = next(self.model.parameters())
        xn = torch.as_tensor(self.norm.x(x), dtype=torch.float32, device=p.device)
        with torch.no_grad():
            mean, head, spread, state = member_moments(self.model, xn, state)
        y = self.norm.y(mean.cpu().double().numpy())
        h = None if head is None else head.cpu().double().numpy()
        s = None if spread is None else spread.cpu().double().numpy()
        stds = {}
        for src in self.std_sources:
            var = raw_variance(src, h, s, y.shape)
            stds[src] = np.sqrt(var) * (1.0 if src == "constant" else self.norm.y_std)
        return y, stds, state

    def _calibrated(self, stds: dict[str, np.ndarray], F: int) -> np.ndarray | None:
        """Per-finger std (N, T, F, J) rad of the chosen source, scaled by the calibration."""
        src = self.std_source
        if src is None:
            return None
        std = from_network(stds[src], self.config.layout, F)
        if self.calibration is not None:
            std = std * self.calibration.scale  # (F, J) broadcast
        return std

    def predict_raw_stds(self, batch: SequenceBatch) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Joint angles ``(N, T, F, J)`` rad and every uncalibrated std source ``name ->
        (N, T, F, J)`` (rad; ones for ``"constant"``), NaN on padding: what calibration fits."""
        F = batch.g.shape[2]
        x, _, _, base = network_arrays(batch, self.config, self.hand)
        y, stds, _ = self._moments(x)
        q = from_network(y, self.config.layout, F)
        if self.config.residual is not None:
            q = q + base[self.config.residual]
        q = mask_padding(np.ascontiguousarray(q), batch.lengths)
        q, _ = clamp_to_limits(q, self.lower_rad, self.upper_rad)  # as predict_with_std
        out = {
            k: mask_padding(
                np.ascontiguousarray(from_network(v, self.config.layout, F)), batch.lengths
            )
            for k, v in stds.items()
        }
        return q, out

    def predict_with_std(self, batch: SequenceBatch) -> tuple[np.ndarray, np.ndarray | None]:
        """Joint angles ``(N, T, F, J)`` rad and their standard deviation ``(N, T, F, J)`` rad
        (calibrated when the run folder has a ``calibration.json``; None for a network with
        neither a variance head, an ensemble nor a calibration); NaN on padding."""
        F = batch.g.shape[2]
        if F != self.hand.n_fingers:
            raise ValueError(f"batch has {F} fingers, the network expects {self.hand.n_fingers}")
        x, _, _, base = network_arrays(batch, self.config, self.hand)
        y, stds, _ = self._moments(x)
        q = from_network(y, self.config.layout, F)
        if self.config.residual is not None:
            q = q + base[self.config.residual]
        q = mask_padding(np.ascontiguousarray(q), batch.lengths)
        q, over = clamp_to_limits(q, self.lower_rad, self.upper_rad)
        n_valid = int(batch.valid.sum())
        self.last_clamped = {
            "values": int(over.sum()),
            "samples": int(over.any(-1).sum()),
            "of_values": n_valid * q.shape[2] * q.shape[3],
            "of_samples": n_valid * q.shape[2],
        }
        std = self._calibrated(stds, F)
        if std is not None:
            std = mask_padding(np.ascontiguousarray(std), batch.lengths)
        return q, std

    def predict(self, batch: SequenceBatch) -> np.ndarray:
        return self.predict_with_std(batch)[0]

    def stream(self, backend: str = "auto") -> Stream:
        """A live stream; ``backend`` is ``"auto"``, ``"numba"``, ``"numpy"``,
        ``"onnxruntime"`` or ``"torch"`` (see :mod:`.streams`; all give the same numbers)."""
        from gripstate.estimators.networks.streams import make_stream

        return make_stream(self, backend)

    @property
    def stream_backend(self) -> str:
        """The backend ``stream()`` runs on here (``"numba"`` or ``"numpy"``), without making
        the stream; recordings store it."""
        from gripstate.estimators.networks.streams import auto_backend

        return auto_backend(self)

    def step_weights(self) -> Any:
        """The current weights as stacked float64 NumPy arrays (:class:`.step.StepWeights`);
        a NumPy stream pulls them once, when it is made."""
        from gripstate.estimators.networks.step import step_weights

        return step_weights(self.model)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "hand": self.hand.name,
            "network": self.config.to_dict(),
            **{k: v for k, v in self.info.items() if k != "name"},
        }
