"""The training run's loss plot."""

from __future__ import annotations

import pytest


def test_the_loss_plot_of_a_negative_log_likelihood_keeps_every_epoch(tmp_path):
    # a variance head's Gaussian NLL goes below 0; a log axis would drop those epochs with a
    # matplotlib warning
    import warnings

    from gripstate.training.train import _plot

    hist = {"epoch": [1, 2, 3], "train_loss": [-0.1, -0.2, -0.7], "eval_epoch": [3],
            "val_loss": [-0.5], "val_mae_rad": [0.1]}  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _plot(tmp_path / "loss.png", hist, "nll")
    assert (tmp_path / "loss.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "losses, scale",
    [([0.4, 0.2, 0.1], "log"), ([0.4, -0.2, 0.1], "linear"), ([-0.1, -0.2], "linear")],
)
def test_the_loss_axis_is_linear_once_a_loss_is_not_positive(losses, scale):
    from gripstate.training.train import loss_axis

    assert loss_axis(losses)[0] == scale
