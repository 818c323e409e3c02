"""``gripstate evaluate``: compare estimators on the same grasps; metrics, figures, report."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from gripstate.scripts._common import (
    RAY_ADDRESS_HELP,
    check_data_rate,
    check_resume_overwrite,
    console,
    user_errors,
)

SPLIT_FILE = "split.json"


def read_grasp_list(path: Path) -> list[str]:
    """Grasp ids from a split file.

    Accepted: a run folder (its ``split.json``), a JSON file holding a list of ids or an
    object with a ``"test"`` list (what ``gripstate train`` writes), or a text file with one
    id per line (blank lines and ``#`` comments ignored).
    """
    if path.is_dir():
        path = path / SPLIT_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such split file")
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
        if isinstance(data, dict):
            if "test" not in data:
                raise ValueError(f"{path}: expected a field 'test' (list of grasp ids)")
            data = data["test"]
        if not isinstance(data, list) or not all(isinstance(g, str | int) for g in data):
            raise ValueError(f"{path}: expected a list of grasp ids (strings)")
        ids = [str(g) for g in data]
    else:
        ids = [s.split("#", 1)[0].strip() for s in text.splitlines()]
        ids = [s for s in ids if s]
    if not ids:
        raise ValueError(f"{path}: the split holds no test grasps")
    return ids


def _run_splits(specs: list[str]) -> dict[str, dict]:
    out = {}
    for spec in specs:
        f = Path(spec) / SPLIT_FILE
        if Path(spec).is_dir() and f.is_file():
            try:
                out[spec] = json.loads(f.read_text(encoding="utf-8"))
            except json.JSONDecodeError:
                continue
    return out


def _parse_kinds(items: list[str]) -> dict[str, str]:
    from gripstate.evaluation.findings import KINDS

    kinds = {}
    for item in items:
        name, sep, kind = item.rpartition("=")
        if not sep or not name or kind not in KINDS:
            raise ValueError(f"--kind {item!r}: expected NAME=KIND with KIND one of {list(KINDS)}")
        kinds[name] = kind
    return kinds


def _fmt(v: float | None) -> str:
    return "--" if v is None else f"{v:.4f}"


def _check_report_folder(out: Path, overwrite: bool) -> None:
    """``--out`` must be new, empty, or (with ``--overwrite``) an evaluation folder.

    An evaluation folder is known by its ``metrics.json`` (``"schema": "gripstate-evaluation"``);
    any other existing file or folder is refused and left as it is.
    """
    from gripstate.evaluation.pipeline import SCHEMA

    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder; refusing to write a report there")
    if not out.exists() or not any(out.iterdir()):
        return
    metrics = out / "metrics.json"
    try:
        schema = json.loads(metrics.read_text(encoding="utf-8")).get("schema")
    except (OSError, ValueError, AttributeError):
        schema = None
    if schema != SCHEMA:
        raise ValueError(
            f"{out}: exists and is not an evaluation folder (no {metrics.name} with schema "
            f"{SCHEMA!r}); refusing to write into it (nothing was changed)"
        )
    if not overwrite:
        raise ValueError(f"{out}: already holds a report (pass --overwrite to replace it)")


def evaluate(
    runs: list[str] = typer.Argument(
        None, help="Run folders of trained networks (gripstate train) to evaluate."
    ),
    data: Path = typer.Option(..., "--data", help="Dataset folder, .parquet or .csv file."),
    estimator: list[str] = typer.Option(
        [],
        "--estimator",
        "-e",
        help="Built-in estimator, run folder, or predictions file (its qhat_* columns, as "
        "gripstate predict writes): openloop, analytical, analytical:0.6, ... "
        "(repeatable; default openloop and analytical when no run folder is given).",
    ),
    test_split: Path = typer.Option(
        None,
        "--test-split",
        help="Grasps to evaluate: split.json (its 'test' list), a run folder, or a text file "
        "with one id per line. Default: the runs' common test split, else every grasp.",
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder for the report."),
    kind: list[str] = typer.Option(
        [],
        "--kind",
        help="Role of an estimator in the findings, NAME=KIND (analytical, equal-finger, "
        "entire-hand, learned, openloop, other); default from its description and name.",
    ),
    example_grasp: str = typer.Option(None, help="Grasp for Fig. 9 (default: median error)."),
    bootstrap: int = typer.Option(1000, help="Bootstrap resamples of whole grasps."),
    seed: int = typer.Option(0, min=0, help="Seed of the bootstrap."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the figures."),
    overwrite: bool = typer.Option(
        False,
        help="Replace a report already in --out (with --folds: delete an earlier evaluation "
        "in --out and start again); anything else in --out is refused and left as it is.",
    ),
    folds: int = typer.Option(
        0,
        "--folds",
        help="Cross-validate with K folds (K >= 2): every network (the run folders' configs, "
        "--model presets) is retrained on each fold's training grasps and scored on its "
        "held-out grasps. 0: evaluate the given runs on one split.",
    ),
    seeds: int = typer.Option(
        1, "--seeds", min=1, help="With --folds: training seeds (and partitions)."
    ),
    split_by_object: bool = typer.Option(
        False, "--split-by-object", help="With --folds: folds of whole objects."
    ),
    model: list[str] = typer.Option(
        [], "--model", "-m", help="With --folds: a network preset to train per fold (repeatable)."
    ),
    epochs: int = typer.Option(
        None, min=1, help="With --folds: epochs per network (default: its own)."
    ),
    workers: int = typer.Option(
        1, min=1, help="With --folds: networks trained at once (processes)."
    ),
    resume: bool = typer.Option(False, help="With --folds: continue an interrupted run in --out."),
    executor: str = typer.Option(
        "local",
        help="With --folds: where the networks train: local (--workers processes) or ray (one "
        "Ray task per network, as many CPUs as its torch threads; a local Ray on this "
        "machine's cores unless --address). Same results for the same seed.",
    ),
    address: str = typer.Option(None, help=RAY_ADDRESS_HELP),
) -> None:
    """Compare estimators on the same grasps: Table II, Fig. 6-9, the paper's findings."""
    if folds:
        _cross_validate(
            runs, data, estimator, out, kind, bootstrap, seed, figures, overwrite, folds, seeds,
            split_by_object, model, epochs, workers, resume, executor, address,
        )  # fmt: skip
        return
    if seeds != 1 or split_by_object or model or workers != 1 or resume:
        with user_errors():
            raise ValueError(
                "--seeds, --split-by-object, --model, --workers and --resume need --folds K"
            )
    if executor != "local" or address:
        with user_errors():
            raise ValueError("--executor and --address need --folds K (they place its training)")
    from gripstate.dataset.io import load_dataset
    from gripstate.dataset.schema import DatasetError, estimate_columns
    from gripstate.dataset.summary import unobserved_joints
    from gripstate.estimators import load_estimator
    from gripstate.evaluation import EvaluationConfig
    from gripstate.evaluation import evaluate as run_evaluation

    with user_errors():
        _check_report_folder(out, overwrite)
        config = EvaluationConfig(
            n_bootstrap=bootstrap, seed=seed, example_grasp=example_grasp, figures=figures
        )
        kinds = _parse_kinds(kind)
        ds = load_dataset(data)
        if any(c in ds.frame for c in estimate_columns(ds.hand)):
            console.print(
                f"[yellow]note:[/] {data} also holds predictions (qhat_*); they are not ground "
                "truth and are ignored here (pass the file as --estimator to score them)",
                highlight=False,
            )
        specs = list(runs or []) + list(estimator)
        if not specs:
            specs = ["openloop", "analytical"]
        named = {}
        for spec in specs:
            est = load_estimator(spec, ds.hand)
            check_data_rate(est, ds)
            name = est.name
            if name in named:  # two runs with one name: tell them apart by folder
                name = f"{est.name} ({Path(spec).name})"
            named[name] = est

        splits = _run_splits([s for s in specs if Path(s).is_dir()])
        provenance: dict = {}
        if test_split is not None:
            grasps = read_grasp_list(test_split)
            provenance = {"split_file": str(test_split), "n_test": len(grasps)}
        else:
            tests = {k: tuple(v.get("test") or ()) for k, v in splits.items() if v.get("test")}
            if len(set(tests.values())) > 1:
                raise ValueError(
                    "the run folders were trained with different test splits "
                    f"({', '.join(tests)}); pass --test-split to choose one"
                )
            if tests:
                grasps = list(next(iter(tests.values())))
                provenance = {"split_file": f"{next(iter(tests))}/{SPLIT_FILE}"}
            else:
                grasps = None
                provenance = {"split_file": None, "note": "every grasp of the dataset"}
                if splits:
                    console.print(
                        "[yellow]warning:[/] no test split given and the runs record none; "
                        "evaluating on every grasp, including any the networks trained on"
                    )
        ids = set(grasps) if grasps is not None else set(ds.grasp_ids)
        never = unobserved_joints(ds, grasps)
        if never:
            cols = [ds.hand.q_column(f.name, j) for j in never for f in ds.hand.fingers]
            raise DatasetError(
                f"{data}: joint {', '.join(never)} has no ground truth in the {len(ids)} "
                f"evaluated grasps ({', '.join(cols)} are all NaN); nothing to score it against"
            )
        for run, split in splits.items():
            seen = ids & set(split.get("train") or [])
            if seen:
                console.print(
                    f"[yellow]warning:[/] {len(seen)} evaluated grasps were training data of "
                    f"{run} (e.g. {sorted(seen)[:3]})"
                )
                provenance.setdefault("overlap_with_training", {})[run] = len(seen)
        metrics = run_evaluation(
            named, ds, grasps, out, config, kinds=kinds, provenance=provenance, progress=True
        )

    _print_summary(metrics, out)


def _print_summary(metrics: dict, out: Path) -> None:
    from rich.table import Table

    joints = metrics["joints"]
    table = Table("estimator", "part", *joints, "overall", title="mean absolute error (rad)")
    for name, e in metrics["estimators"].items():
        for part in ("whole_motion", "end_state"):
            table.add_row(
                name, part.replace("_", " "), *(_fmt(e[part][k]) for k in [*joints, "overall"])
            )
    console.print(table)
    for f in metrics["findings"]:
        colour = {"holds": "green", "fails": "red", "inconclusive": "yellow"}.get(
            f["status"], "dim"
        )
        console.print(f"({f['id']}) {f['claim']} [{colour}]{f['status']}[/] ({f['summary']})")
    console.print(f"report: {out / 'report.html'}  metrics: {out / 'metrics.json'}")


#: Files at the top of a folder that mark another command's output (never evaluate's).
_OTHERS = ("reproduce.json", "config.json", "metadata.json")


def _owns_crossval(out: Path) -> bool:
    """``out`` holds an evaluation: a cross-validation's ``folds.json`` or a report's
    ``metrics.json`` (``report/`` below it, or at the top with one split), and no other
    command's marker (a ``reproduce --folds`` job also holds a ``folds.json``)."""
    from gripstate.crossval import FOLDS_FILE
    from gripstate.evaluation.pipeline import SCHEMA

    if any((out / name).exists() for name in _OTHERS):
        return False
    try:
        folds = json.loads((out / FOLDS_FILE).read_text(encoding="utf-8"))
        if isinstance(folds, dict) and "folds" in folds:
            return True
    except (OSError, ValueError):
        pass
    for metrics in (out / "report" / "metrics.json", out / "metrics.json"):
        try:
            if json.loads(metrics.read_text(encoding="utf-8")).get("schema") == SCHEMA:
                return True
        except (OSError, ValueError, AttributeError):
            pass
    return False


def _check_crossval_folder(
    out: Path, resume: bool, overwrite: bool, inputs: tuple[str | Path, ...], delete: bool = True
) -> None:
    """``--out`` of ``evaluate --folds`` must be new, empty or an earlier evaluation's (which
    ``--overwrite`` deletes and ``--resume`` continues); anything else is refused untouched."""
    from gripstate.crossval import FOLDS_FILE, check_output_folder, crossval_entry, report_entry

    if resume and out.is_dir() and _owns_crossval(out) and not (out / FOLDS_FILE).is_file():
        raise ValueError(
            f"--resume: {out} holds a single-split evaluation, not an interrupted "
            f"cross-validation (no {FOLDS_FILE}): nothing to resume; --overwrite replaces it"
        )

    def entry(rel: str, is_dir: bool) -> bool:
        return rel not in _OTHERS and (crossval_entry(rel, is_dir) or report_entry(rel, is_dir))

    check_output_folder(
        out, "gripstate evaluate", _owns_crossval, entry, resume, overwrite, inputs, delete
    )


def _cross_validate(
    runs, data, estimator, out, kind, bootstrap, seed, figures, overwrite, folds, seeds,
    split_by_object, model, epochs, workers, resume, executor="local", address=None,
) -> None:  # fmt: skip
    from gripstate.crossval import CrossValConfig, cross_validate
    from gripstate.dataset.io import load_dataset
    from gripstate.estimators import load_estimator
    from gripstate.evaluation import EvaluationConfig
    from gripstate.ray_tasks import check_executor
    from gripstate.training.config import load_config, preset

    with user_errors():
        check_resume_overwrite(resume, overwrite)
        check_executor(executor, address)  # Ray missing: one line, before any work
        _check_crossval_folder(out, resume, overwrite, (data, *(runs or [])), delete=False)
        if kind:
            raise ValueError("--kind is not used with --folds: each network records its kind")
        cv = CrossValConfig(
            folds=folds, seeds=seeds, by_object=split_by_object, seed=seed, workers=workers,
            executor=executor, address=address,
        )  # fmt: skip
        ds = load_dataset(data)
        fixed = {}
        for spec in estimator or ([] if (runs or model) else ["openloop", "analytical"]):
            est = load_estimator(spec, ds.hand)
            if Path(spec).is_dir():
                raise ValueError(f"-e {spec}: with --folds, give run folders as arguments")
            fixed[est.name] = est
        trainable = {}
        for spec in runs or []:
            rc = load_config(spec)
            trainable[rc.name if rc.name not in trainable else Path(spec).name] = rc
        for name in model:
            trainable[name] = preset(name)
        if epochs is not None:
            trainable = {n: rc.replace(epochs=epochs) for n, rc in trainable.items()}
        _check_crossval_folder(out, resume, overwrite, (data, *(runs or [])))
        metrics = cross_validate(
            ds, fixed, trainable, out, cv,
            EvaluationConfig(n_bootstrap=bootstrap, seed=seed, figures=figures,
                             title="gripstate: cross-validated evaluation"),
            resume=resume, progress=True,
            log=lambda line: console.print(f"[bold cyan]{line}[/]", highlight=False),
        )  # fmt: skip
    _print_summary(metrics, out / "report")


def register(app: typer.Typer) -> None:
    app.command()(evaluate)
