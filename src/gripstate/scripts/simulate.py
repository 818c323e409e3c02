"""``gripstate simulate`` and ``gripstate render``: the simulated experiment and its pictures."""

from __future__ import annotations

import json
import os
from pathlib import Path

import typer

from gripstate.scripts._common import (
    check_resume_overwrite,
    console,
    positive_float,
    sigterm_interrupts,
    user_errors,
)


def _config(
    grasps_per_object: int | None,
    fixed_objects: bool | None,
    seed: int | None,
    objects: str | None,
    config_file: Path | None,
    randomize: str | None = None,
    base: dict | None = None,
    episodes: str | None = None,
):  # noqa: ANN202 - lazy import
    """The ExperimentConfig: ``base`` (a stored config) or the JSON file, then given options."""
    from gripstate.sim.experiment import ExperimentConfig
    from gripstate.sim.randomize import preset

    base = dict(base or {})
    if config_file is not None:
        try:
            base = json.loads(config_file.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ValueError(
                f"{config_file}: not valid JSON ({e.msg} at line {e.lineno})"
            ) from None
        if not isinstance(base, dict):
            raise ValueError(f"{config_file}: expected a JSON object")
    for key, value in (
        ("grasps_per_object", grasps_per_object),
        ("fixed_objects", fixed_objects),
        ("seed", seed),
    ):
        if value is not None:
            base[key] = value
    if episodes is not None:
        base["episodes"] = episodes
    if objects:
        base["objects"] = [o.strip() for o in objects.split(",") if o.strip()]
    if randomize is not None:
        rc = preset(randomize)
        base["randomize"] = None if rc is None else rc.to_dict()
    try:
        return ExperimentConfig.from_dict(base)
    except ValueError as e:
        where = f"{config_file}: " if config_file is not None else ""
        raise ValueError(f"{where}{e}") from None


def simulate(
    out: Path = typer.Option(
        ..., "--out", "-o", help="Dataset folder (or .parquet/.csv) to write."
    ),
    grasps_per_object: int = typer.Option(None, help="Grasps of each object [default: 3]."),
    fixed_objects: bool = typer.Option(
        None,
        "--fixed-objects/--free-objects",
        help="Weld the objects in place (the analytical model's view) [default: free].",
    ),
    seed: int = typer.Option(None, min=0, help="The one seed of the dataset [default: 0]."),
    workers: int = typer.Option(
        1, min=1, help="Worker processes (or local Ray CPUs); the data does not depend on it."
    ),
    objects: str = typer.Option(None, help="Comma-separated object names (default: all 20)."),
    config_file: Path = typer.Option(
        None, "--config", help="ExperimentConfig as JSON (options above override it)."
    ),
    randomize: str = typer.Option(
        None, "--randomize", help="Domain randomisation: none, narrow or wide [default: none]."
    ),
    resume: bool = typer.Option(
        False, "--resume", help="Continue an interrupted dataset folder (its own settings)."
    ),
    executor: str = typer.Option("local", help="Where grasps run: local or ray."),
    address: str = typer.Option(None, help="Ray cluster address (--executor ray; default local)."),
    part_grasps: int = typer.Option(100, help="Grasps per Parquet part of a dataset folder."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing dataset."),
    episodes: str = typer.Option(
        None,
        "--episodes",
        help="closing (default: the paper's grasps) or cycles (close, hold, open, re-close; "
        "adds a phase column).",
    ),
) -> None:
    """Simulate the paper's experiment (20 objects x 3 grasps by default) into a dataset.

    A dataset folder is written as it goes; if the run is stopped, --resume continues it.
    """
    import time

    from gripstate.sim.corpus import stored_config
    from gripstate.sim.experiment import simulate_to

    with user_errors():
        check_resume_overwrite(resume, overwrite)
        stored = stored_config(out) if resume and out.is_dir() else None
        cfg = _config(
            grasps_per_object,
            fixed_objects,
            seed,
            objects,
            config_file,
            randomize,
            stored,
            episodes,
        )
        start = time.perf_counter()
        with sigterm_interrupts():  # SIGTERM: the same message, exit 143
            try:
                path = simulate_to(
                    cfg,
                    out,
                    workers=workers,
                    overwrite=overwrite,
                    progress=True,
                    resume=resume,
                    executor=executor,
                    address=address,
                    part_grasps=part_grasps,
                )
            except KeyboardInterrupt:
                console.print(
                    f"[yellow]stopped[/]: the finished grasps are in {out}; continue with "
                    f"gripstate simulate --out {out} --resume"
                )
                raise typer.Exit(130) from None
    rand = cfg.randomize.name if cfg.randomize is not None else "none"
    console.print(
        f"[green]wrote {path}[/]: {cfg.n_grasps} grasps in {time.perf_counter() - start:.1f} s "
        f"({'fixed' if cfg.fixed_objects else 'free'} objects, randomize {rand}, seed {cfg.seed})"
    )


def render(
    out: Path = typer.Option(..., "--out", "-o", help="NAME.gif, NAME.mp4, NAME.png or a folder."),
    grasp: str = typer.Option("0", help="Grasp id (e.g. wooden_block-1) or index."),
    grasps_per_object: int = typer.Option(
        None, help="As in the dataset the grasp belongs to [default: 3]."
    ),
    fixed_objects: bool = typer.Option(
        None, "--fixed-objects/--free-objects", help="Weld the object [default: free]."
    ),
    seed: int = typer.Option(
        None, min=0, help="Seed of the dataset the grasp belongs to [default: 0]."
    ),
    objects: str = typer.Option(None, help="Comma-separated object names (default: all 20)."),
    camera: str = typer.Option("side", help="Scene camera: side or top."),
    fps: float = typer.Option(
        25.0, callback=positive_float, help="Frames per second of the output."
    ),
    width: int = typer.Option(480, help="Image width, pixels."),
    height: int = typer.Option(360, help="Image height, pixels."),
    speed: float = typer.Option(
        1.0, callback=positive_float, help="Simulated seconds per second of video."
    ),
    tags: bool = typer.Option(
        False,
        "--tags",
        help="The AprilTag rig: two cameras' videos, sensor rows and true "
        "angles in the folder --out, ready for 'gripstate label' (see docs/groundtruth.md).",
    ),
    exposure_ms: float = typer.Option(0.0, help="--tags: exposure (motion blur), ms."),
    noise: float = typer.Option(2.0, help="--tags: sensor noise, grey levels."),
    codec: str = typer.Option("mp4v", help="--tags: VideoWriter FourCC (mp4v, MJPG, FFV1)."),
    max_frames: int | None = typer.Option(None, help="--tags: frames per grasp (short videos)."),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="Replace an earlier render (--tags: the folder's contents)."
    ),
    config_file: Path = typer.Option(
        None, "--config", help="ExperimentConfig as JSON, as given to simulate."
    ),
    randomize: str = typer.Option(None, "--randomize", help="As given to simulate."),
) -> None:
    """Render simulated grasps headless (MUJOCO_GL=egl unless set): PNG/GIF/MP4, or --tags."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from gripstate.sim.render import render_grasp

    with user_errors():
        cfg = _config(grasps_per_object, fixed_objects, seed, objects, config_file, randomize)
        if tags:
            from gripstate.scripts.groundtruth import render_tags_command

            render_tags_command(out, cfg, grasp, fps, width, height, exposure_ms, noise, codec,
                                max_frames, overwrite)  # fmt: skip
            return
        which: str | int = int(grasp) if grasp.isdigit() else grasp
        info = render_grasp(
            out,
            cfg,
            which,
            fps=fps,
            width=width,
            height=height,
            camera=camera,
            speed=speed,
            overwrite=overwrite,
        )
    console.print(
        f"[green]rendered {info['grasp']}[/] ({info['frames']} frames, "
        f"{info['duration_s']:.2f} s simulated) -> {out}"
    )


def register(app: typer.Typer) -> None:
    app.command()(simulate)
    app.command()(render)
