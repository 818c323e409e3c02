"""Ground truth from AprilTag images: ``gripstate calibrate``, ``label`` and ``tags ...``.

``calibrate`` turns chessboard/ChArUco images into a camera JSON; ``tags init`` writes the
default tag layout, ``tags render`` printable tag PNGs, ``tags calibrate`` the per-tag offsets
from frames at a known pose; ``label`` fills a dataset's ``q`` columns from camera frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from gripstate.scripts._common import console, user_errors

if TYPE_CHECKING:
    import numpy as np

    from gripstate.hand import Hand

tags_app = typer.Typer(
    help="AprilTag layout of the ground-truth rig: init, render printable tags, calibrate.",
    no_args_is_help=True,
)


def calibrate(
    images: Path = typer.Argument(..., help="Folder of calibration board images."),
    out: Path = typer.Option(..., "--out", help="Camera calibration JSON to write."),
    board: str = typer.Option("chessboard", help="chessboard or charuco."),
    cols: int = typer.Option(9, help="Squares along the board's x (columns)."),
    rows: int = typer.Option(6, help="Squares along the board's y (rows)."),
    square_mm: float = typer.Option(25.0, help="Square edge, millimetres."),
    marker_mm: float = typer.Option(18.0, help="ChArUco marker edge, millimetres."),
    dictionary: str = typer.Option("DICT_4X4_50", help="ChArUco marker dictionary (cv2.aruco)."),
    name: str = typer.Option("", help="Camera name (default: the output file's stem)."),
    world_image: Path | None = typer.Option(
        None, help="Image of the board at the rig's world origin: sets the extrinsics."
    ),
    overwrite: bool = typer.Option(False, help="Replace an existing output file."),
) -> None:
    """Calibrate one camera (cv2.calibrateCamera) from a folder of board images."""
    from gripstate.groundtruth.camera import BoardSpec, calibrate_from_images, save_camera

    with user_errors():  # the ground-truth errors are ValueErrors
        spec = BoardSpec(board, cols, rows, square_mm / 1000, marker_mm / 1000, dictionary)
        cam = calibrate_from_images(images, spec, name=name or out.stem, world_image=world_image)
        save_camera(cam, out, overwrite=overwrite)
    views = cam.provenance["views_used"]
    console.print(
        f"[green]{out}[/]: {cam.image_size[0]}x{cam.image_size[1]} px, fx {cam.K[0, 0]:.1f} "
        f"fy {cam.K[1, 1]:.1f} px, RMS reprojection {cam.rms_reprojection_px:.3f} px from "
        f"{len(views)} of {cam.provenance['views_total']} images"
        + (", extrinsics set" if cam.has_extrinsics else ", no extrinsics")
    )


def label(
    dataset: Path = typer.Argument(..., help="Recorded dataset (sensor rows) to label."),
    frames: Path = typer.Option(..., "--frames", help="Camera 1 frames (folder or video)."),
    camera: Path = typer.Option(..., "--camera", help="Camera 1 calibration JSON."),
    tags: Path = typer.Option(..., "--tags", help="Tag layout (JSON/TOML), offsets calibrated."),
    out: Path = typer.Option(..., "--out", help="Labelled dataset to write."),
    frames2: Path | None = typer.Option(None, "--frames2", help="Camera 2 frames."),
    camera2: Path | None = typer.Option(None, "--camera2", help="Camera 2 calibration JSON."),
    max_gap_ms: float = typer.Option(50.0, help="Longest frame interval interpolated, ms."),
    sync_tol_ms: float = typer.Option(1000 / 60, help="Two cameras' frames fused within, ms."),
    max_dropout_frames: int = typer.Option(
        0, help="Unseen frames tolerated before a finger's sequence ends (0 = seed paper)."
    ),
    time_offset_ms: float = typer.Option(0.0, help="Added to every frame time, ms."),
    fps: float | None = typer.Option(None, help="Frame rate for videos/images without times."),
    overwrite: bool = typer.Option(False, help="Replace an existing output dataset."),
) -> None:
    """Fill a dataset's joint angles from AprilTag frames of one or two cameras."""
    from rich.progress import Progress

    from gripstate.dataset import load_dataset
    from gripstate.groundtruth.apriltag import load_layout
    from gripstate.groundtruth.camera import load_camera
    from gripstate.groundtruth.label import (
        LabelConfig,
        discover_frames,
        label_dataset,
        write_labelled,
    )

    with user_errors():  # the ground-truth errors are ValueErrors
        if (frames2 is None) != (camera2 is None):
            raise ValueError("--frames2 and --camera2 go together")
        config = LabelConfig(
            max_gap_s=max_gap_ms / 1000,
            sync_tol_s=sync_tol_ms / 1000,
            max_dropout_frames=max_dropout_frames,
            time_offset_s=time_offset_ms / 1000,
            fps=fps,
        )
        ds = load_dataset(dataset)
        layout = load_layout(tags, ds.hand)
        cams = [load_camera(camera)] + ([load_camera(camera2)] if camera2 else [])
        paths = [frames] + ([frames2] if frames2 else [])
        sources = [
            discover_frames(p, ds.grasp_ids, config.fps, config.time_offset_s) for p in paths
        ]
        total = sum(len(s.files) for src in sources for s in src.values() if s.files) or None
        with Progress(console=console, transient=True) as progress:
            task = progress.add_task("frames", total=total)
            frame, report = label_dataset(
                ds, sources, cams, layout, config, on_frame=lambda: progress.advance(task)
            )
        write_labelled(
            ds, frame, report, out, cams, layout, config, [str(p) for p in paths], overwrite
        )
    labelled = [v["labelled_fraction"] for v in report.per_grasp.values()]
    rate = f"{report.frame_rate_hz:.1f} Hz" if report.frame_rate_hz else "unknown rate"
    console.print(
        f"[green]{out}[/]: {len(labelled)} grasps, frames at {rate}, "
        f"{100 * sum(labelled) / max(len(labelled), 1):.1f}% of joint values labelled"
    )


@tags_app.command("init")
def tags_init(
    out: Path = typer.Option(..., "--out", help="Tag layout JSON to write."),
    tag_size_mm: float = typer.Option(16.0, help="Black-square edge of the printed tags, mm."),
    overwrite: bool = typer.Option(False, help="Replace an existing file."),
) -> None:
    """Write the default layout: id 0 palm, then one tag per link (A1..A3 = 1..3, ...)."""
    from gripstate.groundtruth.apriltag import default_layout, save_layout
    from gripstate.hand import ROBOTIQ_3F

    with user_errors():  # the ground-truth errors are ValueErrors
        save_layout(default_layout(ROBOTIQ_3F, tag_size_mm / 1000), out, overwrite)
    console.print(f"[green]{out}[/]: default layout for {ROBOTIQ_3F.name}, offsets uncalibrated")


@tags_app.command("render")
def tags_render(
    out: Path = typer.Option(..., "--out", help="Folder for the tag PNGs."),
    tags: Path | None = typer.Option(None, "--tags", help="Layout (default: tags init's)."),
    dpi: int = typer.Option(600, help="Printer resolution, dots per inch."),
) -> None:
    """Write one printable PNG per tag, sized for the layout's tag size at --dpi."""
    from PIL import Image

    from gripstate.groundtruth.apriltag import default_layout, load_layout, tag_image
    from gripstate.hand import ROBOTIQ_3F

    with user_errors():  # the ground-truth errors are ValueErrors
        if dpi < 72:
            raise ValueError(f"--dpi {dpi}: expected at least 72")
        layout = load_layout(tags, ROBOTIQ_3F) if tags else default_layout(ROBOTIQ_3F)
        out.mkdir(parents=True, exist_ok=True)
        for t in layout.tags:
            size_m = layout.size_of(t.id)
            px_per_bit = max(1, round(size_m / 0.0254 * dpi / 8))
            img = tag_image(t.id, px_per_bit=px_per_bit, margin_bits=1)
            where = "palm" if t.finger is None else f"{t.finger}{'palm' if t.link == 0 else t.link}"
            path = out / f"tag36h11_{t.id:03d}_{where}_{size_m * 1000:g}mm.png"
            Image.fromarray(img).save(path, dpi=(dpi, dpi))  # PNG pHYs keeps the print size
    printed = 8 * px_per_bit / dpi * 25.4
    console.print(
        f"[green]{out}[/]: {len(layout.tags)} tags; print at {dpi} dpi, no scaling (black "
        f"square {printed:.2f} mm for the last one; white border included)"
    )


@tags_app.command("calibrate")
def tags_calibrate(
    frames: Path = typer.Option(..., "--frames", help="Camera 1 images at the known pose."),
    camera: Path = typer.Option(..., "--camera", help="Camera 1 calibration JSON."),
    tags: Path = typer.Option(..., "--tags", help="Tag layout to calibrate."),
    out: Path = typer.Option(..., "--out", help="Calibrated layout JSON to write."),
    pose_deg: list[str] = typer.Option(
        ["0,0,0"],
        help="Known joint angles, deg, F&H convention: '3,0,-3' for every finger, or "
        "'A:3,0,-3' for one (repeatable).",
    ),
    frames2: Path | None = typer.Option(None, "--frames2", help="Camera 2 images."),
    camera2: Path | None = typer.Option(None, "--camera2", help="Camera 2 calibration JSON."),
    overwrite: bool = typer.Option(False, help="Replace an existing file."),
) -> None:
    """Calibrate each tag's offset on its link from images of the hand at a known pose."""
    import cv2
    import numpy as np

    from gripstate.groundtruth.angles import calibrate_offsets, estimate_camera_rotations
    from gripstate.groundtruth.apriltag import load_layout, make_detector, observe_tags, save_layout
    from gripstate.groundtruth.camera import IMAGE_SUFFIXES, load_camera
    from gripstate.hand import ROBOTIQ_3F

    with user_errors():  # the ground-truth errors are ValueErrors
        if (frames2 is None) != (camera2 is None):
            raise ValueError("--frames2 and --camera2 go together")
        layout = load_layout(tags, ROBOTIQ_3F)
        hand = layout.hand
        q = _parse_pose(pose_deg, hand)
        cams = [load_camera(camera)] + ([load_camera(camera2)] if camera2 else [])
        det = make_detector()
        per_cam = []
        for folder, cam in zip([frames] + ([frames2] if frames2 else []), cams, strict=True):
            files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise ValueError(f"{folder}: no images")
            obs = []
            for f in files:
                img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
                if img is None:
                    raise ValueError(f"{f}: cannot read the image")
                obs.append(observe_tags(img, cam, layout, det, source=str(f)))
            per_cam.append(obs)
        frames_obs = [list(f) for f in zip(*per_cam, strict=False)]  # static pose: pair by order
        R = estimate_camera_rotations(frames_obs, cams)
        calibrated = calibrate_offsets(layout, frames_obs, cams, np.radians(q), R)
        save_layout(calibrated, out, overwrite)
    console.print(
        f"[green]{out}[/]: offsets of {len(calibrated.tags)} tags from {len(frames_obs)} "
        f"frame(s) at the known pose"
    )


def _parse_pose(specs: list[str], hand: Hand) -> np.ndarray:
    """(F, J) degrees from '--pose-deg' values ('3,0,-3' or 'A:3,0,-3')."""
    import numpy as np

    q = np.zeros((hand.n_fingers, hand.n_joints))
    for spec in specs:
        finger, _, values = spec.rpartition(":")
        try:
            v = [float(x) for x in values.split(",")]
        except ValueError:
            raise ValueError(f"--pose-deg {spec!r}: expected numbers like '3,0,-3'") from None
        if len(v) != hand.n_joints:
            raise ValueError(f"--pose-deg {spec!r}: expected {hand.n_joints} angles")
        if finger:
            q[hand.finger_names.index(hand.finger(finger.strip()).name)] = v
        else:
            q[:] = v
    return q


def register(app: typer.Typer) -> None:
    app.command()(calibrate)
    app.command()(label)
    app.add_typer(tags_app, name="tags")
