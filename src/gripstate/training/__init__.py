"""Training of the learned estimators: configs and presets, the loop, run folders, tuning.

Python API for a pipeline::

    from gripstate.training import preset, train
    run_dir = train(dataset, preset("entire-hand", epochs=300), "runs/entire-hand",
                    train_grasps=train_ids, test_grasps=test_ids)
    est = gripstate.estimators.networks.load_run(run_dir)
"""

from gripstate.training.config import (
    PAPER_MODELS,
    PRESETS,
    RunConfig,
    TrainConfig,
    load_config,
    preset,
)
from gripstate.training.train import train

__all__ = [
    "PAPER_MODELS",
    "PRESETS",
    "RunConfig",
    "TrainConfig",
    "load_config",
    "preset",
    "train",
]
