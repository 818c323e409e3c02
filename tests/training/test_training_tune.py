"""Tuning with Optuna: one worker on SQLite, and two workers sharing a PostgreSQL study.

The PostgreSQL test starts a real server in a temporary folder on a free port. It needs the
server binaries (``initdb``, ``pg_ctl``, ``postgres``) on PATH or under
``/usr/lib/postgresql/*/bin`` (Debian/Ubuntu package ``postgresql``) and, when the tests run
as root, a ``postgres`` system user to run the server as (the package creates it). Without
binaries the test is skipped, unless ``GRIPSTATE_REQUIRE_POSTGRES=1`` makes that a failure.
"""

from __future__ import annotations

import glob
import json
import os
import pwd
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from gripstate.dataset import write_dataset


def _pg_bin(name: str) -> str | None:
    found = shutil.which(name)
    if found:
        return found
    hits = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return hits[-1] if hits else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def postgres_url():
    """A throw-away PostgreSQL server; yields its URL, stops it afterwards."""
    initdb, pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
    if not (initdb and pg_ctl):
        if os.environ.get("GRIPSTATE_REQUIRE_POSTGRES") == "1":
            pytest.fail("PostgreSQL binaries (initdb, pg_ctl) not found")
        pytest.skip("PostgreSQL server binaries not installed (apt-get install postgresql)")
    user = None
    if os.geteuid() == 0:  # initdb refuses to run as root
        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no 'postgres' user to run the server")
    root = Path(tempfile.mkdtemp(prefix="gripstate-pg-"))
    data = root / "data"
    if user is not None:
        os.chown(root, user.pw_uid, user.pw_gid)
    run_as = {"user": user.pw_uid, "group": user.pw_gid} if user else {}
    port = _free_port()
    log = root / "server.log"
    try:
        subprocess.run(
            [initdb, "-D", str(data), "-U", "postgres", "-A", "trust", "--no-sync"],
            check=True, capture_output=True, **run_as,
        )  # fmt: skip
        opts = f"-h 127.0.0.1 -p {port} -k {root} -c fsync=off"
        subprocess.run(
            [pg_ctl, "-D", str(data), "-o", opts, "-l", str(log), "-w", "-t", "30", "start"],
            check=True, capture_output=True, **run_as,
        )  # fmt: skip
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    except subprocess.CalledProcessError as e:
        text = log.read_text() if log.exists() else ""
        pytest.fail(f"could not start PostgreSQL: {e.stderr.decode()} {text}")
    finally:
        subprocess.run(
            [pg_ctl, "-D", str(data), "-m", "immediate", "stop"], capture_output=True, **run_as
        )
        shutil.rmtree(root, ignore_errors=True)


def _tune_cmd(data: Path, out: Path, storage: str | None, trials: int) -> list[str]:
    cmd = [sys.executable, "-c", "from gripstate.cli import app; app()", "tune", str(data),
           "--model", "entire-hand", "--out", str(out), "--trials", str(trials),
           "--epochs", "6", "--hidden", "4,12", "--layers", "1,1", "--study", "two-workers",
           "--quiet"]  # fmt: skip
    return cmd + (["--storage", storage] if storage else [])


def test_training_tune_with_sqlite_writes_a_usable_best_config(make_synthetic_dataset, tmp_path):
    from gripstate.training import load_config
    from gripstate.training.tune import TuneConfig, tune

    ds = make_synthetic_dataset(n_grasps=6, seed=2)
    tc = TuneConfig(model="entire-hand", trials=3, epochs=6, hidden=(4, 12), layers=(1, 2),
                    head=(4, 16), seed=0, prune_warmup_epochs=2)  # fmt: skip
    result = tune(ds, tc, tmp_path / "tune", progress=False)
    assert (tmp_path / "tune" / "study.db").is_file()
    assert result["trials"] == 3
    best = load_config(tmp_path / "tune" / "best.json")
    assert best.network.layers == result["params"]["layers"]
    assert best.network.hidden == result["params"]["hidden"]
    assert best.train.lr == pytest.approx(result["params"]["lr"])
    assert 4 <= best.network.hidden <= 12 and best.train.epochs == 6
    # A second call (another worker on this machine) joins the same study.
    result2 = tune(ds, TuneConfig(**{**tc.__dict__, "trials": 1}), tmp_path / "tune",
                   progress=False)  # fmt: skip
    assert result2["trials"] == 4


def test_training_tune_two_workers_share_one_postgres_study(
    make_synthetic_dataset, tmp_path, postgres_url
):
    import optuna

    ds = make_synthetic_dataset(n_grasps=6, seed=2)
    write_dataset(ds.frame, tmp_path / "data", ds.metadata)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(
            _tune_cmd(tmp_path / "data", tmp_path / f"w{i}", postgres_url, trials=2),
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )  # fmt: skip
        for i in range(2)
    ]
    t0 = time.time()
    outs = [p.communicate(timeout=180)[0].decode() for p in procs]
    for p, out in zip(procs, outs, strict=True):
        assert p.returncode == 0, out
    assert time.time() - t0 < 180
    from gripstate.training.tune import storage_url

    study = optuna.load_study(study_name="two-workers", storage=storage_url(postgres_url, tmp_path))
    trials = study.trials
    assert len(trials) == 4
    assert sorted(t.number for t in trials) == [0, 1, 2, 3]
    workers = {t.user_attrs["worker"] for t in trials}
    assert len(workers) == 2  # both processes ran trials of the one study
    states = {t.state for t in trials}
    assert states <= {optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED}
    for i in range(2):
        best = json.loads((tmp_path / f"w{i}" / "best.json").read_text())
        assert best["study"] == "two-workers" and best["tune"]["storage"] is None
