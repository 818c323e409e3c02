"""The run folder: everything a trained network is, in files that never need unpickling.

::

    RUN_DIR/
      config.json         format, hand, network config, training config (with the sample
                          rate trained at, ``training.sample_rate_hz``), input channels
      model.safetensors   the weights (the best checkpoint), float32
      normalisation.json  input and output normalisation
      split.json          dataset, train / validation / test grasp ids   (written by training)
      versions.json       gripstate, torch, numpy, python versions
      calibration.json    std source and per-joint scale fitted on validation grasps
                          (optional; see :mod:`.uncertainty`)
      history.json        loss per epoch                                  (written by training)
      loss.png            loss curves                                     (written by training)
      checkpoint/         the last training state, for resuming           (written by training)

:func:`load_run` checks everything it reads and names the file and field at fault: a missing
file, a malformed JSON, another hand, an input size that does not match the features, weights
whose names or shapes do not match the config.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from gripstate.estimators.networks.config import NetworkConfig
from gripstate.estimators.networks.estimator import NetworkEstimator, input_names
from gripstate.estimators.networks.features import feature_names
from gripstate.estimators.networks.model import Normalisation, RecurrentNet, io_sizes
from gripstate.estimators.networks.uncertainty import CALIBRATION_FILE, Calibration
from gripstate.hand import Hand, HandError
from gripstate.provenance import json_default, versions

__all__ = [
    "RUN_FORMAT",
    "RUN_FORMAT_VERSION",
    "RunError",
    "load_run",
    "save_run",
    "write_json",
    "save_tensors",
    "versions",
    "CONFIG_FILE",
    "WEIGHTS_FILE",
    "NORMALISATION_FILE",
    "VERSIONS_FILE",
    "CALIBRATION_FILE",
]

RUN_FORMAT = "gripstate-run"
RUN_FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
NORMALISATION_FILE = "normalisation.json"
VERSIONS_FILE = "versions.json"
REQUIRED = (CONFIG_FILE, WEIGHTS_FILE, NORMALISATION_FILE)


class RunError(ValueError):
    """A run folder is missing, incomplete, corrupt, or does not fit the data."""


def _atomic(path: Path, write) -> None:
    """Write through a temporary file beside ``path`` (normal permissions), then rename."""
    from gripstate.dataset.io import atomic_output

    with atomic_output(path) as tmp:
        write(str(tmp))


def write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Atomic JSON write (temp file, then rename)."""
    text = json.dumps(obj, indent=2, default=json_default)
    _atomic(Path(path), lambda tmp: Path(tmp).write_text(text + "\n", encoding="utf-8"))


def save_tensors(path: str | os.PathLike[str], tensors: dict, metadata: dict[str, str]) -> None:
    """Atomic safetensors write of ``name -> tensor`` (contiguous CPU copies)."""
    from safetensors.torch import save_file

    flat = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    _atomic(Path(path), lambda tmp: save_file(flat, tmp, metadata=metadata))


def save_run(
    run_dir: str | os.PathLike[str],
    est: NetworkEstimator,
    training: dict[str, Any] | None = None,
    weights: dict | None = None,
) -> Path:
    """Write config, weights, normalisation and versions of ``est`` into ``run_dir``.

    Args:
        run_dir: the folder (created if needed).
        est: the estimator.
        training: the resolved training config and anything else worth keeping (JSON-able).
        weights: a state dict to store instead of the estimator's current one (e.g. the best
            checkpoint).
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    state = weights if weights is not None else est.model.state_dict()
    save_tensors(
        run_dir / WEIGHTS_FILE,
        state,
        {"format": RUN_FORMAT, "format_version": str(RUN_FORMAT_VERSION)},
    )
    write_json(run_dir / NORMALISATION_FILE, est.norm.to_dict())
    write_json(
        run_dir / CONFIG_FILE,
        {
            "format": RUN_FORMAT,
            "format_version": RUN_FORMAT_VERSION,
            "name": est.name,
            "hand": est.hand.to_dict(),
            "network": est.config.to_dict(),
            "inputs": {"size": est.model.n_in, "channels": input_names(est.config, est.hand)},
            "outputs": {"size": est.model.n_out, "unit": "rad"},
            "grasp_modes": list(est.grasp_modes),
            "training": training or {},
        },
    )
    write_json(run_dir / VERSIONS_FILE, versions())
    if est.calibration is not None:
        write_json(run_dir / CALIBRATION_FILE, est.calibration.to_dict())
    return run_dir


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise RunError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except UnicodeDecodeError:
        raise RunError(f"{path}: not a UTF-8 text file") from None


def read_run_config(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The parsed config.json of a run folder, with its format checked."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"{run_dir}: no such run folder")
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise RunError(f"{run_dir}: missing file {CONFIG_FILE} (not a gripstate run folder?)")
    cfg = _read_json(path)
    if not isinstance(cfg, dict) or cfg.get("format") != RUN_FORMAT:
        got = cfg.get("format") if isinstance(cfg, dict) else type(cfg).__name__
        raise RunError(f"{path}: field 'format' is {got!r}, expected {RUN_FORMAT!r}")
    v = cfg.get("format_version")
    if not isinstance(v, int) or not 1 <= v <= RUN_FORMAT_VERSION:
        raise RunError(
            f"{path}: field 'format_version' is {v!r}; this gripstate reads 1..{RUN_FORMAT_VERSION}"
        )
    for key in ("hand", "network", "inputs", "outputs", "training"):  # objects where present
        if key in cfg and cfg[key] is not None and not isinstance(cfg[key], dict):
            raise RunError(
                f"{path}: field {key!r} is a {type(cfg[key]).__name__}, expected an object"
            )
    return cfg


def load_run(run_dir: str | os.PathLike[str], hand: Hand | None = None) -> NetworkEstimator:
    """Load a trained estimator from a run folder (safetensors + JSON only, no pickle).

    Args:
        run_dir: the folder written by ``gripstate train``.
        hand: if given, the run must have been trained for a hand with the same fingers,
            joints and sensors.
    Raises:
        RunError: missing file, malformed or mismatched content; the message names the file.
    """
    run_dir = Path(run_dir)
    cfg = read_run_config(run_dir)
    for name in REQUIRED:
        if not (run_dir / name).is_file():
            raise RunError(f"{run_dir}: missing file {name} (incomplete run folder)")
    cpath = run_dir / CONFIG_FILE
    for key in ("hand", "network"):
        if key not in cfg:
            raise RunError(f"{cpath}: missing field {key!r}")
    try:
        run_hand = Hand.from_dict(cfg["hand"], source=f"{cpath}: field 'hand'")
    except HandError as e:
        raise RunError(str(e)) from None
    if hand is not None:
        same = (
            hand.finger_names == run_hand.finger_names
            and hand.q_columns == run_hand.q_columns
            and hand.c_columns == run_hand.c_columns
        )
        if not same:
            raise RunError(
                f"{run_dir}: trained for hand {run_hand.name!r} (columns "
                f"{run_hand.g_columns + run_hand.c_columns}), but the data's hand {hand.name!r} "
                f"has {hand.g_columns + hand.c_columns}"
            )
    try:
        config = NetworkConfig.from_dict(cfg["network"], source=f"{cpath}: field 'network'")
    except ValueError as e:
        raise RunError(str(e)) from None
    try:
        norm = Normalisation.from_dict(
            _read_json(run_dir / NORMALISATION_FILE), source=str(run_dir / NORMALISATION_FILE)
        )
    except RunError:
        raise
    except ValueError as e:
        raise RunError(str(e)) from None

    names = input_names(config, run_hand)
    d_finger = len(feature_names(config, run_hand))
    n_in, n_out = io_sizes(config, run_hand.n_fingers, d_finger, run_hand.n_joints)
    declared = (cfg.get("inputs") or {}).get("size")
    if declared is not None and declared != n_in:
        raise RunError(
            f"{cpath}: field 'inputs.size' is {declared}, but the features "
            f"{list(config.features)} of hand {run_hand.name!r} make {n_in} inputs"
        )
    if norm.x_names != names:
        raise RunError(
            f"{run_dir / NORMALISATION_FILE}: input channels {norm.x_names[:6]}... "
            f"({len(norm.x_names)}) do not match the network's {names[:6]}... ({n_in})"
        )
    if norm.y_mean.shape != (n_out,):
        raise RunError(
            f"{run_dir / NORMALISATION_FILE}: {norm.y_mean.shape[0]} outputs, the network has "
            f"{n_out}"
        )

    model = RecurrentNet(config, n_in, n_out)
    state = _read_weights(run_dir / WEIGHTS_FILE)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise RunError(
            f"{run_dir / WEIGHTS_FILE}: weights do not match the config in {CONFIG_FILE} "
            f"(missing {missing[:4]}, unexpected {extra[:4]})"
        )
    for k, v in expected.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise RunError(
                f"{run_dir / WEIGHTS_FILE}: tensor {k!r} has shape {tuple(state[k].shape)}, "
                f"the config in {CONFIG_FILE} needs {tuple(v.shape)} (input size or units differ)"
            )
        if not bool(state[k].isfinite().all()):
            raise RunError(f"{run_dir / WEIGHTS_FILE}: tensor {k!r} holds NaN or infinity")
    model.load_state_dict({k: state[k].float() for k in expected})
    info = {
        "name": cfg.get("name", f"network-{config.layout}"),
        "run": str(run_dir),
        "training": cfg.get("training", {}),
    }
    est = NetworkEstimator(config, run_hand, model, norm, info)
    rate = info["training"].get("sample_rate_hz") if isinstance(info["training"], dict) else None
    if rate is not None and not (isinstance(rate, int | float) and rate > 0):
        raise RunError(f"{cpath}: field 'training.sample_rate_hz' is {rate!r}, expected Hz > 0")
    est.sample_rate_hz = None if rate is None else float(rate)  # None: an older run folder
    est.grasp_modes = _grasp_modes(cfg, cpath)
    try:
        cal = Calibration.read(run_dir / CALIBRATION_FILE)
    except ValueError as e:
        raise RunError(str(e)) from None
    if cal is not None:
        if cal.source not in est.std_sources:
            raise RunError(
                f"{run_dir / CALIBRATION_FILE}: std source {cal.source!r}, but this network "
                f"has {list(est.std_sources)}"
            )
        if cal.scale.shape != (run_hand.n_fingers, run_hand.n_joints):
            raise RunError(
                f"{run_dir / CALIBRATION_FILE}: scale of shape {cal.scale.shape}, expected "
                f"({run_hand.n_fingers}, {run_hand.n_joints})"
            )
        est.calibration = cal
    return est


def _grasp_modes(cfg: dict[str, Any], cpath: Path) -> tuple[str, ...]:
    """config.json's ``grasp_modes`` (runs written before the field existed: basic)."""
    modes = cfg.get("grasp_modes", ["basic"])
    known = ("basic", "pinch", "wide", "scissor")
    if not isinstance(modes, list) or not modes or any(m not in known for m in modes):
        raise RunError(
            f"{cpath}: field 'grasp_modes' is {modes!r}, expected a non-empty list of {known}"
        )
    return tuple(modes)


def _read_weights(path: Path) -> dict:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as e:
        raise RunError(f"{path}: not a readable safetensors file ({e})") from None
