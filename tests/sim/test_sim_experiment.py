"""The simulated experiment: dataset contract, provenance, determinism, objects that move."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from gripstate.cli import app
from gripstate.dataset import load_dataset
from gripstate.hand import ROBOTIQ_3F
from gripstate.sim.experiment import ExperimentConfig, simulate
from gripstate.sim.objects import object_names

# every category, soft and stiff (a subset keeps the tests fast)
SUBSET = (
    "water_bottle",
    "squeeze_bottle",
    "paperback",
    "power_drill",
    "wooden_block",
    "foam_block",
    "rubber_ball",
    "baseball",
    "soda_can",
    "mug",
)


@pytest.fixture(scope="module")
def free():
    return simulate(
        ExperimentConfig(objects=SUBSET, grasps_per_object=1, seed=7), workers=2, progress=False
    )


@pytest.fixture(scope="module")
def fixed():
    cfg = ExperimentConfig(objects=SUBSET, grasps_per_object=1, seed=7, fixed_objects=True)
    return simulate(cfg, workers=2, progress=False)


def test_dataset_follows_the_contract_and_stores_provenance(free, tmp_path):
    from gripstate.dataset import write_dataset

    path = write_dataset(free.frame, tmp_path / "ds", free.metadata)
    ds = load_dataset(path)  # validates every row
    assert ds.grasp_ids == [f"{o}-1" for o in SUBSET]
    assert ds.metadata.sensor_rate_hz == 50.0 and ds.metadata.ground_truth_rate_hz == 30.0
    prov = ds.metadata.provenance
    assert prov["seed"] == 7
    assert ExperimentConfig.from_dict(prov["config"]) == ExperimentConfig(
        objects=SUBSET, grasps_per_object=1, seed=7
    )
    assert len(prov["model"]["fingers"]) == ROBOTIQ_3F.n_fingers
    assert {"mass_kg", "friction", "pos_m", "scale"} <= set(prov["grasps"][0]["object"])
    assert prov["versions"]["mujoco"] != "absent"
    assert prov["summary"]["mujoco_warnings"] == 0
    for seq in ds.sequences():
        dt = np.diff(seq.t)
        np.testing.assert_allclose(dt, 0.02, atol=1e-9)  # 50 Hz rows
        assert 50 <= len(seq.t) <= 400
        assert np.all(seq.g[0] == ROBOTIQ_3F.motor_open)  # starts fully open
        # zeroed at the start on a 5-sample mean (gripstate.sensing): row 0 reads only its ADC
        # noise above that mean, a few LSB at most
        assert np.all(seq.c[0] < 0.005)
        assert np.all(np.diff(seq.g, axis=0) >= -1)  # closing only


def test_free_objects_move_and_fixed_ones_do_not(free, fixed):
    moved = [
        g["object_moved_mm"] > 3 or g["object_turned_deg"] > 3
        for g in free.metadata.provenance["grasps"]
    ]
    assert np.mean(moved) >= 0.5
    for g in fixed.metadata.provenance["grasps"]:
        assert g["object_moved_mm"] == 0 and g["object_turned_deg"] == 0


def test_fingers_do_not_behave_alike(free):
    b = free.batch()
    q = b.q  # (N, T, F, J)
    diff = np.nanmean(np.abs(q[:, :, 1] - q[:, :, 2]))  # B and C side by side
    assert diff > np.radians(0.5)


def test_analytical_estimator_is_worse_with_free_objects(free, fixed):
    from gripstate.estimators import load_estimator

    def err(ds):
        b = ds.batch()
        return {
            name: float(np.nanmean(np.abs(load_estimator(name, ROBOTIQ_3F).predict(b) - b.q)))
            for name in ("openloop", "analytical")
        }

    e_free, e_fixed = err(free), err(fixed)
    print(
        f"\nanalytical mean error: fixed {e_fixed['analytical']:.3f} rad, "
        f"free {e_free['analytical']:.3f} rad; open loop fixed {e_fixed['openloop']:.3f}, "
        f"free {e_free['openloop']:.3f}"
    )
    assert e_free["analytical"] > 1.2 * e_fixed["analytical"]
    assert e_fixed["analytical"] < e_fixed["openloop"]


def test_same_seed_same_data_whatever_the_workers(free):
    one = simulate(
        ExperimentConfig(objects=SUBSET[:3], grasps_per_object=1, seed=7), workers=1, progress=False
    )
    sub = free.frame[free.frame["grasp"].isin(one.grasp_ids)].reset_index(drop=True)
    pd.testing.assert_frame_equal(one.frame, sub)
    other = simulate(
        ExperimentConfig(objects=SUBSET[:1], grasps_per_object=1, seed=8), progress=False
    )
    first = one.frame[one.frame["grasp"] == other.grasp_ids[0]]
    assert len(first) != len(other.frame) or not np.allclose(
        first[ROBOTIQ_3F.c_columns].to_numpy(), other.frame[ROBOTIQ_3F.c_columns].to_numpy()
    )


def test_config_validation_and_round_trip():
    cfg = ExperimentConfig(grasps_per_object=2, seed=3, fixed_objects=True)
    assert ExperimentConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.n_grasps == 2 * len(object_names()) == 40
    with pytest.raises(ValueError, match="unknown object 'teapot'"):
        ExperimentConfig(objects=("teapot",))
    with pytest.raises(ValueError, match="grasps_per_object"):
        ExperimentConfig(grasps_per_object=0)
    with pytest.raises(ValueError, match="unknown fields"):
        ExperimentConfig.from_dict({"seeds": 1})


def test_simulate_command_writes_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "sim"
    args = ["simulate", "--out", str(out), "--objects", "soda_can", "--grasps-per-object", "1"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    ds = load_dataset(out)
    assert ds.grasp_ids == ["soda_can-1"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2 and "already exists" in r.output
    r = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path / "x"), "--objects", "teapot"])
    assert r.exit_code == 2 and "teapot" in r.output


def test_simulate_config_file_keeps_its_fields_unless_an_option_is_given(tmp_path):
    import json

    from gripstate.scripts.simulate import _config

    f = tmp_path / "world.json"
    f.write_text(json.dumps({"seed": 101, "fixed_objects": True, "grasps_per_object": 2}))
    cfg = _config(None, None, None, None, f)
    assert (cfg.seed, cfg.fixed_objects, cfg.grasps_per_object) == (101, True, 2)
    cfg = _config(None, False, 5, "soda_can", f)  # options given override the file
    assert (cfg.seed, cfg.fixed_objects, cfg.objects) == (5, False, ("soda_can",))
    assert _config(None, None, None, None, None) == ExperimentConfig()


@pytest.mark.parametrize("world", ["free", "fixed", "shifted"])
def test_development_worlds_are_valid_experiment_configs(world):
    import json
    from pathlib import Path

    path = Path(__file__).parents[2] / "benchmarks" / "worlds" / "dev" / f"{world}.json"
    cfg = ExperimentConfig.from_dict(json.loads(path.read_text()))
    assert cfg != ExperimentConfig() and cfg.seed != 0 and cfg.n_grasps == 60


def test_a_physics_blow_up_is_simulated_again_with_a_redrawn_object(monkeypatch):
    """A grasp whose recorded angles leave the limits (a contact blow-up, found at 2,000
    `wide` grasps: one sample of B1 at -0.216 rad) is redrawn from its own seeded stream,
    counted in its record, and the same plan gives the same redrawn grasp again."""
    import gripstate.sim.experiment as ex

    cfg = ExperimentConfig(objects=("soda_can",), grasps_per_object=1, seed=7)
    plan = ex.plan_grasps(cfg)[0]
    clean = ex.simulate_grasp(cfg, ROBOTIQ_3F, plan)
    assert "physics_redraws" not in clean.info
    real = ex.camera_ground_truth
    calls = []

    def blow_up_first(truth_t, truth_q, t, camera, rng):
        q, cam = real(truth_t, truth_q, t, camera, rng)
        calls.append(1)
        if len(calls) % 2 == 1:  # every first simulation of a grasp blows up at sample 3
            q = q.copy()
            q[3, 1, 0] = -0.216 - 0.1
        return q, cam

    monkeypatch.setattr(ex, "camera_ground_truth", blow_up_first)
    redone = ex.simulate_grasp(cfg, ROBOTIQ_3F, plan)
    assert redone.info["physics_redraws"] == 1
    assert redone.info["physics_failure"] == "B1 = -0.316 rad at sample 3"
    assert redone.info["object"] != clean.info["object"]  # another draw of the same object
    again = ex.simulate_grasp(cfg, ROBOTIQ_3F, plan)
    assert again.info == redone.info and np.array_equal(again.arrays["q"], redone.arrays["q"])

    def always(truth_t, truth_q, t, camera, rng):
        q, cam = real(truth_t, truth_q, t, camera, rng)
        return np.full_like(q, 9.0), cam

    monkeypatch.setattr(ex, "camera_ground_truth", always)
    with pytest.raises(ex.SimulationError, match="grasp soda_can-1: the joint angles left"):
        ex.simulate_grasp(cfg, ROBOTIQ_3F, plan)
