"""``gripstate export``: a trained run folder as an ONNX graph of one time step."""

from __future__ import annotations

from pathlib import Path

import typer

from gripstate.scripts._common import console, user_errors


def _written_by_export(path: Path) -> bool:
    """Whether ``path`` is an ONNX file that ``gripstate export`` wrote."""
    from gripstate.estimators.networks.export import EXPORT_FORMAT

    try:
        import onnx

        model = onnx.load(str(path), load_external_data=False)
    except Exception:  # noqa: BLE001 - anything unreadable is "not ours"
        return False
    return any(p.key == "format" and p.value == EXPORT_FORMAT for p in model.metadata_props)


def export(
    run_dir: Path = typer.Argument(..., help="Run folder written by gripstate train."),
    out: Path = typer.Option(..., "--out", "-o", help="The .onnx file to write."),
    sample_rate: float = typer.Option(
        None,
        "--sample-rate",
        help="Sample rate in Hz for the metadata, for a run that does not record its data's "
        "(default: the run's; another rate is refused).",
    ),
    opset: int = typer.Option(17, "--opset", help="ONNX opset (17 or later)."),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="Replace an existing --out written by gripstate export."
    ),
) -> None:
    """Write RUN as an ONNX graph of one time step, recurrent state as inputs and outputs.

    Inputs g (F,), c (F, S) and the state (all zeros at a grasp's first sample); outputs q
    (F, J) rad inside the joint limits, clamped (F, J) and the next state. Normalisation,
    features and every ensemble member are inside; it runs in ONNX Runtime without torch.
    """
    with user_errors():
        if not 17 <= opset <= 21:
            raise ValueError(f"--opset: expected 17..21, got {opset}")
        if sample_rate is not None and not sample_rate > 0:
            raise ValueError(f"--sample-rate: expected a positive rate in Hz, got {sample_rate}")
        if out.exists():
            if not overwrite:
                raise ValueError(f"{out}: exists; pass --overwrite to replace it")
            if out.is_dir() or not _written_by_export(out):
                raise ValueError(
                    f"{out}: exists and is not an ONNX file written by gripstate export; "
                    "refusing to replace it"
                )
        try:
            import onnx  # noqa: F401
        except ImportError:
            raise ValueError(
                "gripstate export needs the onnx package (pip install 'gripstate[onnx]')"
            ) from None
        from gripstate.estimators.networks import load_run
        from gripstate.estimators.networks.export import export_onnx, state_spec

        est = load_run(run_dir)
        recorded = (est.info.get("training") or {}).get("sensor_rate_hz")
        rate = sample_rate if sample_rate is not None else recorded
        if rate is None:
            raise ValueError(
                f"{run_dir}: the run does not record its data's sample rate (trained by "
                "an older gripstate); pass --sample-rate HZ"
            )
        if recorded is not None and abs(float(rate) - float(recorded)) > 1e-6 * float(recorded):
            # a recurrent network's dynamics are its training rate's: another rate in the
            # metadata would have a ROS node run it at the wrong rate without a word
            raise ValueError(
                f"--sample-rate {sample_rate:g}: {run_dir} was trained on {recorded:g} Hz data "
                "and runs at that rate only (leave --sample-rate out)"
            )
        path = export_onnx(est, out, sample_rate_hz=rate, opset=opset)
    state = ", ".join(s["input"] for s in state_spec(est))
    console.print(
        f"[green]{path}[/]: {est.name}, one step at {rate:g} Hz, opset {opset}; inputs g, c "
        f"and state {state}; outputs q (rad, inside the joint limits), clamped and the state"
    )


def register(app: typer.Typer) -> None:
    app.command()(export)
