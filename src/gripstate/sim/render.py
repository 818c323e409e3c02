"""Pictures and videos of one simulated grasp, rendered headless.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when it is first imported: set it to
``egl`` (GPU or Mesa EGL) or ``osmesa`` (software) *before* importing mujoco. The ``render``
command sets ``egl`` when nothing is set.

Output by file name: ``NAME.gif`` (Pillow), ``NAME.mp4`` (OpenCV, mp4v), ``NAME.png`` (one still
of the final frame), anything else a folder of ``frame_00000.png`` files.
"""

from __future__ import annotations

import os
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.hand import ROBOTIQ_3F, Hand
from gripstate.sim.experiment import (
    ExperimentConfig,
    place_object,
    plan_grasps,
    simulate_grasp,
)
from gripstate.sim.grasp import run_grasp

__all__ = ["render_grasp"]


MARKER = "gripstate render"  # PNG "Software" text / GIF comment: what --overwrite may replace


def _is_our_image(path: Path) -> bool:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            info = dict(im.info)
    except (OSError, UnidentifiedImageError):
        return False
    comment = info.get("comment", b"")
    comment = comment.decode("latin-1") if isinstance(comment, bytes) else str(comment)
    return info.get("Software") == MARKER or comment == MARKER


def check_render_out(out: str | os.PathLike[str], overwrite: bool) -> None:
    """Refuse an existing output, and with ``overwrite`` anything render did not write.

    Render's own: a PNG or GIF carrying :data:`MARKER`, any ``.mp4`` (it has no place for a
    marker), a folder holding only ``frame_*.png``. Raises ValueError naming the path.
    """
    out = Path(out)
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        return
    if not overwrite:
        raise ValueError(f"{out}: already exists (pass --overwrite to replace it)")
    refuse = f"{out}: exists and was not written by gripstate render; refusing to replace it"
    if out.is_dir():
        foreign = [p.name for p in out.iterdir() if not re.fullmatch(r"frame_\d+\.png", p.name)]
        if foreign:
            raise ValueError(f"{refuse} (it holds {foreign[0]!r}; nothing was changed)")
        return
    if out.suffix.lower() in (".png", ".gif") and not _is_our_image(out):
        raise ValueError(f"{refuse} (nothing was changed)")


def _write_frames(frames: list[np.ndarray], out: Path, fps: float) -> list[Path]:
    from PIL import Image, PngImagePlugin

    png_info = PngImagePlugin.PngInfo()
    png_info.add_text("Software", MARKER)

    out.parent.mkdir(parents=True, exist_ok=True)
    suffix = out.suffix.lower()
    if suffix == ".gif":
        tmp = out.with_name(f".{out.name}.tmp.gif")
        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(
            tmp,
            save_all=True,
            append_images=imgs[1:],
            duration=int(1000 / fps),
            loop=0,
            comment=MARKER,
        )
        os.replace(tmp, out)
        return [out]
    if suffix == ".mp4":
        import cv2

        tmp = out.with_name(f".{out.name}.tmp.mp4")
        h, w = frames[0].shape[:2]
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise ValueError(f"{out}: OpenCV cannot write MP4 here; use .gif or PNG frames")
        for f in frames:
            writer.write(f[:, :, ::-1])
        writer.release()
        os.replace(tmp, out)
        return [out]
    if suffix == ".png":
        tmp = out.with_name(f".{out.name}.tmp.png")
        Image.fromarray(frames[-1]).save(tmp, format="PNG", pnginfo=png_info)
        os.replace(tmp, out)
        return [out]
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, f in enumerate(frames):
        p = out / f"frame_{i:05d}.png"
        Image.fromarray(f).save(p, pnginfo=png_info)
        paths.append(p)
    return paths


#: The largest image side rendered (pixels): offscreen framebuffers beyond what the GL
#: driver allows fail deep inside MuJoCo; 8192 is within every current driver's limit.
MAX_IMAGE_PX = 8192


def check_image_size(width: int, height: int) -> None:
    """Refuse an image size MuJoCo's offscreen buffer cannot take (one clear message)."""
    for name, v in (("width", width), ("height", height)):
        if not 16 <= v <= MAX_IMAGE_PX:
            raise ValueError(f"--{name} {v}: expected 16 to {MAX_IMAGE_PX} pixels")


def render_grasp(
    out: str | os.PathLike[str],
    config: ExperimentConfig | None = None,
    grasp: str | int = 0,
    hand: Hand = ROBOTIQ_3F,
    fps: float = 25.0,
    width: int = 480,
    height: int = 360,
    camera: str = "side",
    speed: float = 1.0,
    overwrite: bool = False,
    physics_redraws: int | None = None,
) -> dict[str, Any]:
    """Simulate one grasp of the experiment and write what a camera sees.

    Args:
        out: output path (.gif, .mp4, .png, or a folder for PNG frames).
        config: the experiment (default: the default dataset's); the grasp is the same as in
            ``simulate(config)``.
        grasp: grasp id (e.g. ``"wooden_block-1"``) or index in the plan.
        fps: frames per second of the output, in video time.
        width, height: image size in pixels.
        camera: a camera of the scene: ``"side"`` or ``"top"``.
        speed: simulated seconds per second of video (2 = twice as fast).
        overwrite: replace an earlier output of render (see :func:`check_render_out`).
        physics_redraws: the grasp's ``physics_redraws`` in the dataset's record (0 when it
            has none), when the caller has it; None simulates the grasp once first to learn it.
    Returns:
        ``{"files": [...], "frames": n, "grasp": id, "object": name, "duration_s": ...}``.
    """
    import mujoco

    if fps <= 0 or speed <= 0:
        raise ValueError("fps and speed must be positive")
    check_image_size(width, height)
    check_render_out(out, overwrite)
    config = config or ExperimentConfig()
    plans = plan_grasps(config, hand)
    if isinstance(grasp, int):
        if not 0 <= grasp < len(plans):
            raise ValueError(f"grasp index {grasp}: expected 0..{len(plans) - 1}")
        plan = plans[grasp]
    else:
        by_id = {p.grasp_id: p for p in plans}
        if grasp not in by_id:
            raise ValueError(f"unknown grasp {grasp!r}; expected one of {list(by_id)[:6]} ...")
        plan = by_id[grasp]
    w = plan.world
    # the dataset's grasp: one that the physics blew up in was simulated again with its object
    # redrawn (simulate_grasp), so learn which draw the dataset kept, and render that one
    redraw = physics_redraws
    if redraw is None:
        redraw = simulate_grasp(config, hand, plan).info.get("physics_redraws", 0)
    obj, model, _ = place_object(config, hand, plan, redraw)
    try:
        model.camera(camera)
    except KeyError:
        raise ValueError(f"unknown camera {camera!r}; expected 'side' or 'top'") from None
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    renderer = mujoco.Renderer(model, height=height, width=width)
    frames: list[np.ndarray] = []
    period = speed / fps
    next_t = [0.0]

    def on_tick(t: float, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if t + 1e-9 >= next_t[0]:
            renderer.update_scene(d, camera=camera)
            frames.append(renderer.render().copy())
            next_t[0] += period

    physics = replace(w.physics, truth_tail_s=0.0)
    rec = run_grasp(hand, w.mp, physics, obj, fixed=w.fixed, on_tick=on_tick, model=model)
    renderer.close()
    files = _write_frames(frames, Path(out), fps)
    return {
        "files": [str(f) for f in files],
        "frames": len(frames),
        "grasp": plan.grasp_id,
        "object": obj.name,
        "duration_s": float(rec.t[-1]),
    }
