"""Rendering a simulated grasp headless (a subprocess, so MUJOCO_GL is set before mujoco loads)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from PIL import Image

RENDER = (
    "from gripstate.cli import app; app(['render', '--out', {out!r}, '--grasp', "
    "'soda_can-1', '--objects', 'soda_can', '--grasps-per-object', '1', '--fps', '4', "
    "'--width', '160', '--height', '120'])"
)


def _render(out: str, backend: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    return subprocess.run(
        [sys.executable, "-c", RENDER.format(out=out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope="module")
def backend(tmp_path_factory) -> str:
    errors = []
    for b in ("egl", "osmesa"):
        r = _render(str(tmp_path_factory.mktemp("probe") / "probe.png"), b)
        if r.returncode == 0:
            return b
        errors.append(f"{b}: {r.stderr.strip().splitlines()[-1:]}")
    pytest.skip(f"no headless OpenGL (install libegl1 or libosmesa6): {errors}")


def test_render_gif_and_png_frames(tmp_path, backend):
    gif = tmp_path / "grasp.gif"
    r = _render(str(gif), backend)
    assert r.returncode == 0, r.stderr
    img = Image.open(gif)
    assert img.size == (160, 120)
    assert img.n_frames > 10  # a few seconds at 4 fps
    frames = tmp_path / "frames"
    assert _render(str(frames), backend).returncode == 0
    pngs = sorted(frames.glob("frame_*.png"))
    assert len(pngs) == img.n_frames
    first, last = Image.open(pngs[0]), Image.open(pngs[-1])
    assert first.tobytes() != last.tobytes()  # the fingers moved
    from gripstate.sim.render import check_render_out

    check_render_out(gif, overwrite=True)  # marked as render's own: --overwrite may replace them
    check_render_out(frames, overwrite=True)


def test_render_replaces_only_its_own_output(tmp_path):
    """No rendering needed: the output is checked before anything is simulated."""
    from gripstate.sim.render import MARKER, render_grasp

    photo = tmp_path / "photo.png"
    Image.new("RGB", (4, 4)).save(photo)
    before = photo.read_bytes()
    with pytest.raises(ValueError, match="already exists"):
        render_grasp(photo)
    with pytest.raises(ValueError, match="not written by gripstate render"):
        render_grasp(photo, overwrite=True)
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="holds 'notes.txt'"):
        render_grasp(folder, overwrite=True)
    assert photo.read_bytes() == before and (folder / "notes.txt").read_text() == "mine"
    from PIL import PngImagePlugin

    from gripstate.sim.render import check_render_out

    info = PngImagePlugin.PngInfo()
    info.add_text("Software", MARKER)
    ours = tmp_path / "ours.png"
    Image.new("RGB", (4, 4)).save(ours, pnginfo=info)
    check_render_out(ours, overwrite=True)  # render's own: may be replaced
    gif = tmp_path / "ours.gif"
    Image.new("RGB", (4, 4)).save(gif, comment=MARKER)
    check_render_out(gif, overwrite=True)


# spies on which object draw render places; {patch} and {call} are each test's own
SPY = """
import gripstate.sim.experiment as ex
import gripstate.sim.render as r
seen = []
{patch}
place = r.place_object
def spy(config, hand, plan, redraw=0):
    seen.append(redraw)
    return place(config, hand, plan, redraw)
r.place_object = spy
cfg = ex.ExperimentConfig(objects=("soda_can",), grasps_per_object=1)
r.render_grasp({out!r}, cfg, "soda_can-1", fps=4, width=160, height=120{call})
print("redraw", seen[-1])
"""

BLOW_UP_FIRST = """
real, n = ex.camera_ground_truth, [0]
def blow_up_first(*a):
    q, cam = real(*a)
    n[0] += 1
    if n[0] == 1:  # the grasp's first simulation leaves the limits, as a physics blow-up does
        q = q.copy()
        q[3, 1, 0] = -1.0
    return q, cam
ex.camera_ground_truth = blow_up_first
"""

NO_SIMULATION = """
def no_simulation(*a, **k):
    raise AssertionError("simulated to learn a redraw the caller gave")
r.simulate_grasp = no_simulation
"""


def _render_spied(tmp_path, backend, patch: str, call: str = "") -> str:
    """stdout of a headless subprocess rendering soda_can-1 with ``patch`` applied."""
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    script = SPY.format(patch=patch, call=call, out=str(tmp_path / "x.png"))
    r = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_render_draws_the_object_the_dataset_kept_after_a_physics_redraw(tmp_path, backend):
    assert "redraw 1" in _render_spied(tmp_path, backend, BLOW_UP_FIRST)


def test_render_takes_a_known_redraw_without_simulating_the_grasp_first(tmp_path, backend):
    out = _render_spied(tmp_path, backend, NO_SIMULATION, ", physics_redraws=2")
    assert "redraw 2" in out
