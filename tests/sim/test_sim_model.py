"""The MJCF model: generated from the Hand, committed as a model folder, compiles and steps."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

import gripstate
from gripstate.hand import ROBOTIQ_3F
from gripstate.sim.grasp import PhysicsParams, build_model, closing_axis_centre_m, palm_face_x_m
from gripstate.sim.mjcf import (
    Cam,
    FingerParams,
    ModelParams,
    model_folder_texts,
    names,
    sample_finger_params,
)
from gripstate.sim.objects import OBJECTS, sample_object

MODEL_DIR = Path(gripstate.__file__).parent / "models" / "robotiq_3f"


def test_committed_model_folder_is_what_the_generator_makes():
    for name, text in model_folder_texts(ROBOTIQ_3F).items():
        committed = (MODEL_DIR / name).read_text(encoding="utf-8")
        assert committed == text, f"{name} is stale: regenerate with write_model_folder"
    assert (MODEL_DIR / "README.md").exists()


@pytest.mark.parametrize("file", ["robotiq_3f.xml", "scene.xml"])
def test_model_folder_compiles_and_steps_without_warnings(file):
    model = mujoco.MjModel.from_xml_path(str(MODEL_DIR / file))
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=1000)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos))


def test_model_has_every_joint_sensor_and_motor_of_the_hand():
    model = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "robotiq_3f.xml"))
    for f in ROBOTIQ_3F.fingers:
        model.actuator(names.motor(f.name))
        model.tendon(names.drive(f.name))
        for j in f.joints:
            jm = model.joint(names.joint(f.name, j.name))
            assert jm.range[0] == pytest.approx(j.lower_rad, abs=1e-5)
            assert jm.range[1] == pytest.approx(j.upper_rad, abs=1e-5)
        for s in f.sensors:
            model.sensor(names.touch(f.name, s))
    assert model.nu == ROBOTIQ_3F.n_fingers
    assert model.nsensor == ROBOTIQ_3F.n_fingers * ROBOTIQ_3F.n_sensors


def test_every_object_scene_compiles_and_steps_without_warnings():
    rng = np.random.default_rng(0)
    pp = PhysicsParams()
    mp = ModelParams(fingers=sample_finger_params(ROBOTIQ_3F, rng))
    for spec in OBJECTS:
        obj = sample_object(
            spec, rng, palm_face_x_m(), closing_axis_centre_m(ROBOTIQ_3F), pp.hand_height_m
        )
        for fixed in (False, True):
            model = build_model(ROBOTIQ_3F, mp, obj, fixed, pp.hand_height_m)
            data = mujoco.MjData(model)
            mujoco.mj_step(model, data, nstep=200)
            assert sum(w.number for w in data.warning) == 0, spec.name
            assert (model.njnt == 9) == fixed, spec.name  # a free object adds its freejoint


def test_cam_inverse_and_flat_beyond_closed():
    finger = ROBOTIQ_3F.fingers[0]
    for p in (FingerParams(), FingerParams(cam_gain=1.01, g_offset_counts=1.2)):
        cam = Cam.for_finger(finger, p)
        g = np.linspace(10, 235, 50)
        np.testing.assert_allclose(cam.motor_position(cam.target(g)), g, atol=1e-9)
        assert np.all(np.diff(cam.target(g)) > 0)
    cam = Cam.for_finger(finger, FingerParams())
    assert cam.target(250.0) == pytest.approx(cam.target(240.0))


def test_finger_variations_are_seeded_and_differ_between_fingers():
    a = sample_finger_params(ROBOTIQ_3F, np.random.default_rng(3))
    b = sample_finger_params(ROBOTIQ_3F, np.random.default_rng(3))
    assert a == b
    assert len({p.preload_nm for p in a}) == ROBOTIQ_3F.n_fingers
    with pytest.raises(ValueError, match="preload_nm"):
        FingerParams(preload_nm=(0.5, -1.0, 0.2))
