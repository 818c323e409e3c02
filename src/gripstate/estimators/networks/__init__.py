"""Learned estimators: the seed paper's recurrent networks and gripstate's own, as run folders.

* :class:`NetworkConfig`: the architecture (layout, cell, sizes, features, residual target).
* :class:`NetworkEstimator`: a trained network behind the common interface (``predict``,
  ``stream``), with its input normalisation.
* :func:`load_run` / :func:`save_run`: the run folder (safetensors + JSON, never a pickle).

Training lives in :mod:`gripstate.training`; this package only needs torch to *use* a network.
"""

from gripstate.estimators.networks.config import FEATURES, NetworkConfig
from gripstate.estimators.networks.estimator import NetworkEstimator, NetworkStream
from gripstate.estimators.networks.model import Normalisation, RecurrentNet
from gripstate.estimators.networks.run import RunError, load_run, read_run_config, save_run

__all__ = [
    "FEATURES",
    "NetworkConfig",
    "NetworkEstimator",
    "NetworkStream",
    "Normalisation",
    "RecurrentNet",
    "RunError",
    "load_run",
    "read_run_config",
    "save_run",
]
