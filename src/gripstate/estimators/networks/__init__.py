"""Learned estimators: the seed paper's recurrent networks and gripstate's own, as run folders.

* :class:`NetworkConfig`: the architecture (layout, cell, sizes, features, residual target).
* :class:`NetworkEstimator`: a trained network behind the common interface (``predict``,
  ``stream``), with its input normalisation.
* :func:`load_run` / :func:`save_run`: the run folder (safetensors + JSON, never a pickle).
* :mod:`.streams`: the live forms (NumPy, ONNX Runtime, torch eager), :mod:`.step` the NumPy
  step, :mod:`.export` the ONNX step graph.

Training lives in :mod:`gripstate.training`; this package only needs torch to *use* a network.
"""

from gripstate.estimators.networks.config import FEATURES, NetworkConfig
from gripstate.estimators.networks.estimator import NetworkEstimator
from gripstate.estimators.networks.model import Normalisation, RecurrentNet
from gripstate.estimators.networks.run import RunError, load_run, read_run_config, save_run
from gripstate.estimators.networks.streams import (
    STREAM_BACKENDS,
    NumbaStream,
    NumpyStream,
    OnnxStream,
    TorchStream,
)

__all__ = [
    "FEATURES",
    "NetworkConfig",
    "NetworkEstimator",
    "NumbaStream",
    "NumpyStream",
    "OnnxStream",
    "STREAM_BACKENDS",
    "TorchStream",
    "Normalisation",
    "RecurrentNet",
    "RunError",
    "load_run",
    "read_run_config",
    "save_run",
]
