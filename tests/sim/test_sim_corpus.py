"""Dataset folders written as they go: parts, resume after SIGKILL / SIGTERM, Ray executor."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import load_dataset
from gripstate.dataset.schema import DatasetError
from gripstate.sim.corpus import read_state, write_corpus
from gripstate.sim.experiment import ExperimentConfig, simulate
from gripstate.sim.randomize import WIDE

SRC = str(Path(__file__).resolve().parents[2] / "src")
CFG = ExperimentConfig(objects=("soda_can", "baseball"), grasps_per_object=4, seed=3)


@pytest.fixture(scope="module")
def reference() -> pd.DataFrame:
    """The same grasps simulated in memory in one go."""
    return simulate(CFG, progress=False).frame


def _loaded(path: Path) -> pd.DataFrame:
    return load_dataset(path).frame


def _same(frame: pd.DataFrame, ref: pd.DataFrame) -> None:
    ref = ref.copy()
    for c in ("grasp", "object"):
        ref[c] = ref[c].astype(str)
    pd.testing.assert_frame_equal(frame, ref, check_dtype=False)


def test_folder_is_written_in_parts_in_plan_order(tmp_path, reference):
    out = write_corpus(CFG, tmp_path / "ds", part_grasps=3, progress=False)
    parts = sorted((out / "data").glob("*.parquet"))
    assert [p.name for p in parts] == [
        "part-00000.parquet",
        "part-00001.parquet",
        "part-00002.parquet",
    ]
    assert not (out / ".pending").exists()
    _same(_loaded(out), reference)
    prov = load_dataset(out).metadata.provenance
    assert prov["status"] == "complete" and prov["summary"]["grasps"] == 8
    assert [g["grasp"] for g in prov["grasps"]] == [
        f"{o}-{k}" for o in CFG.objects for k in (1, 2, 3, 4)
    ]


def _start(out: Path, log: Path, *extra: str) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-c",
        "from gripstate.cli import app; app()",
        "simulate",
        "--out",
        str(out),
        "--objects",
        ",".join(CFG.objects),
        "--grasps-per-object",
        str(CFG.grasps_per_object),
        "--seed",
        str(CFG.seed),
        "--part-grasps",
        "2",
        *extra,
    ]
    env = {**os.environ, "PYTHONPATH": SRC}
    with open(log, "wb") as f:  # a file, not a pipe: nothing waits for the workers' end of it
        return subprocess.Popen(cmd, env=env, stdout=f, stderr=subprocess.STDOUT)


def _wait_for(out: Path, grasps: int, proc: subprocess.Popen, timeout_s: float = 60) -> int:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        assert proc.poll() is None, "the run ended early"
        try:
            infos, _, waiting = read_state(out)
        except (OSError, DatasetError, ValueError, KeyError):
            infos, waiting = {}, {}
        if len(infos) + len(waiting) >= grasps:
            return len(infos) + len(waiting)
        time.sleep(0.05)
    raise AssertionError(f"no {grasps} grasps in {timeout_s} s")


def _orphans(token: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if token in (d / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_run_keeps_finished_grasps_and_resumes_to_the_same_data(tmp_path, reference, sig):
    out = tmp_path / f"ds-{sig.name}"
    log_path = tmp_path / "log.txt"
    proc = _start(out, log_path, "--workers", "2")
    seen = _wait_for(out, 3, proc)
    proc.send_signal(sig)
    rc = proc.wait(timeout=30)
    log = log_path.read_text(errors="replace")
    if sig == signal.SIGTERM:
        assert rc == 143 and "--resume" in log, log  # 128 + SIGTERM: stopped, not Ctrl-C
    else:
        assert rc == -9
    deadline = time.monotonic() + 10  # workers die with the parent
    while _orphans(str(out)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _orphans(str(out)) == []
    infos, parts, waiting = read_state(out)
    assert len(infos) + len(waiting) >= seen  # nothing finished was lost
    if parts:  # between kill and resume the folder is a valid partial dataset
        partial = load_dataset(out)
        assert partial.metadata.provenance["status"] == "partial"
        assert set(partial.grasp_ids) <= set(reference["grasp"])
    r = CliRunner().invoke(app, ["simulate", "--out", str(out), "--resume"])
    assert r.exit_code == 0, r.output
    _same(_loaded(out), reference)
    assert load_dataset(out).metadata.provenance["status"] == "complete"


def test_resume_refuses_another_config_and_overwrite_refuses_foreign_folders(tmp_path):
    out = tmp_path / "ds"
    small = ExperimentConfig(objects=("soda_can",), grasps_per_object=1, seed=1)
    write_corpus(small, out, progress=False)
    with pytest.raises(DatasetError, match=r"another configuration.*seed"):
        write_corpus(
            ExperimentConfig(objects=("soda_can",), grasps_per_object=1, seed=2), out, resume=True
        )
    with pytest.raises(DatasetError, match="already exists"):
        write_corpus(small, out, progress=False)
    assert write_corpus(small, out, resume=True, progress=False) == out  # complete: nothing to do
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(DatasetError, match="replaces only a dataset written by gripstate simulate"):
        write_corpus(small, foreign, overwrite=True, progress=False)
    assert (foreign / "notes.txt").read_text() == "keep me"
    r = CliRunner().invoke(app, ["simulate", "--out", str(out), "--resume", "--seed", "2"])
    assert r.exit_code == 2 and "another configuration" in r.output


def test_ray_executor_gives_the_local_executor_s_data(tmp_path):
    ray = pytest.importorskip("ray")
    cfg = ExperimentConfig(objects=("soda_can", "mug"), grasps_per_object=1, seed=4, randomize=WIDE)
    local = simulate(cfg, workers=1, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = simulate(cfg, workers=2, executor="ray", progress=False)
        out = write_corpus(cfg, tmp_path / "ray", executor="ray", workers=2, progress=False)
    finally:
        ray.shutdown()
    pd.testing.assert_frame_equal(remote.frame, local.frame)
    assert remote.metadata.provenance["grasps"] == local.metadata.provenance["grasps"]
    _same(_loaded(out), local.frame)


def test_bad_executor_choices_are_refused_before_anything_is_written(tmp_path):
    out = tmp_path / "x"
    base = ["simulate", "--out", str(out), "--objects", "soda_can", "--grasps-per-object", "1"]
    r = CliRunner().invoke(app, [*base, "--executor", "dask"])
    assert r.exit_code == 2 and "--executor" in r.output and "dask" in r.output
    r = CliRunner().invoke(app, [*base, "--address", "ray://head:10001"])
    assert r.exit_code == 2 and "--address: only with --executor ray" in r.output
    r = CliRunner().invoke(app, [*base, "--workers", "0"])
    assert r.exit_code == 2 and "--workers" in r.output
    assert not out.exists()


def test_the_simulator_runs_without_ray_and_says_what_is_missing():
    script = (
        "import sys; sys.modules['ray'] = None\n"
        "from gripstate.sim.experiment import ExperimentConfig, simulate\n"
        "cfg = ExperimentConfig(objects=('soda_can',), grasps_per_object=1)\n"
        "assert len(simulate(cfg, progress=False).grasp_ids) == 1\n"
        "try:\n"
        "    simulate(cfg, executor='ray', progress=False)\n"
        "except ValueError as e:\n"
        "    print(e)\n"
    )
    env = {**os.environ, "PYTHONPATH": SRC}
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Ray is not installed here (pip install 'gripstate[ray]')" in r.stdout


def test_reproduce_resume_continues_a_simulation_stopped_part_way(tmp_path, monkeypatch):
    import gripstate.sim.executors as executors
    from gripstate.reproduce import ReproduceConfig, _load_or_simulate

    cfg = ReproduceConfig(objects=("soda_can", "baseball"), grasps_per_object=1, seed=3)
    real = executors.run_grasps

    def one_then_stop(*args, **kwargs):  # the run is stopped after its first grasp
        for k, r in enumerate(real(*args, **kwargs)):
            if k == 1:
                raise KeyboardInterrupt
            yield r

    monkeypatch.setattr(executors, "run_grasps", one_then_stop)
    with pytest.raises(KeyboardInterrupt):
        _load_or_simulate(cfg, tmp_path, resume=False, progress=False, log=None)
    monkeypatch.setattr(executors, "run_grasps", real)
    assert read_state(tmp_path / "data")[2]  # the first grasp waits in .pending
    ds = _load_or_simulate(cfg, tmp_path, resume=True, progress=False, log=None)
    assert ds.grasp_ids == ["soda_can-1", "baseball-1"]
    assert ds.metadata.provenance["status"] == "complete"
