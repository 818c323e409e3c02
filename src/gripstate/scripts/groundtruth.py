"""Ground truth from AprilTag images: ``gripstate calibrate``, ``label`` and ``tags ...``.

``calibrate`` turns chessboard/ChArUco images into a camera JSON; ``tags init`` writes the
default tag layout, ``tags render`` printable tag PNGs, ``tags calibrate`` the per-tag offsets
from frames at a known pose; ``label`` fills a dataset's ``q`` columns from camera frames.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from gripstate.scripts._common import console, positive_float, sigterm_interrupts, user_errors

if TYPE_CHECKING:
    import numpy as np

    from gripstate.hand import Hand

tags_app = typer.Typer(
    help="AprilTag layout of the ground-truth rig: init, render printable tags, calibrate.",
    no_args_is_help=True,
)


def calibrate(
    images: Path = typer.Argument(..., help="Folder of calibration board images, or a video."),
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
    max_views: int = typer.Option(60, help="Most images used, evenly spaced (videos)."),
    overwrite: bool = typer.Option(False, help="Replace an existing output file."),
) -> None:
    """Calibrate one camera (cv2.calibrateCamera) from board images (a folder or a video)."""
    from gripstate.groundtruth.camera import (
        CALIBRATE_TOOL,
        BoardSpec,
        calibrate_from_images,
        save_camera,
    )

    with user_errors():  # the ground-truth errors are ValueErrors
        spec = BoardSpec(board, cols, rows, square_mm / 1000, marker_mm / 1000, dictionary)
        if max_views < 4:
            raise ValueError(f"--max-views {max_views}: expected at least 4")
        cam = calibrate_from_images(
            images, spec, name=name or out.stem, world_image=world_image, max_views=max_views
        )
        save_camera(cam, out, overwrite=overwrite, replaces_tool=CALIBRATE_TOOL)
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
    max_gap_ms: float = typer.Option(
        50.0, callback=positive_float, help="Longest frame interval interpolated, ms."
    ),
    sync_tol_ms: float = typer.Option(1000 / 60, help="Two cameras' frames fused within, ms."),
    max_dropout_frames: int = typer.Option(
        0, help="Unseen frames tolerated before a finger's sequence ends (0 = seed paper)."
    ),
    time_offset_ms: float = typer.Option(0.0, help="Added to every frame time, ms."),
    fps: float | None = typer.Option(
        None, callback=positive_float, help="Frame rate for videos/images without times."
    ),
    rule: str = typer.Option(
        "finger",
        help="finger: a finger counts as seen when all its joints are (seed paper); "
        "joint: every joint on its own.",
    ),
    min_labelled: float = typer.Option(
        10.0, help="Fail (exit 2, saying why) below this % of joint values labelled; 0 = never."
    ),
    estimate_offset: bool = typer.Option(
        False, help="Estimate the camera-to-sensor clock offset from the motion, and report it."
    ),
    max_offset_ms: float = typer.Option(1000.0, help="Search range of --estimate-offset, ms."),
    container_times: bool = typer.Option(
        True, help="Video frame times from the container's time stamps (else index / fps)."
    ),
    report_dir: Path | None = typer.Option(
        None, "--report", help="Folder for the QA report (coverage plot, per-frame CSV)."
    ),
    overlay: list[str] = typer.Option(
        [],
        help="Frame to draw with its detected tags in the report: 'GRASP:INDEX' or 'INDEX' "
        "(repeatable).",
    ),
    overwrite: bool = typer.Option(
        False, help="Replace an existing output dataset (and an earlier --report)."
    ),
) -> None:
    """Fill a dataset's joint angles from AprilTag frames (folders or videos) of one or two cameras.

    One video (or folder) per camera for a dataset of several grasps is one recording of the
    whole session, cut into the grasps by the sensor recording.
    """
    from rich.progress import Progress

    from gripstate.dataset import load_dataset
    from gripstate.groundtruth.apriltag import load_layout
    from gripstate.groundtruth.camera import load_camera
    from gripstate.groundtruth.label import (
        SESSION,
        LabelConfig,
        LabelError,
        discover_frames,
        label_dataset,
        write_labelled,
    )

    with user_errors():  # the ground-truth errors are ValueErrors
        if (frames2 is None) != (camera2 is None):
            raise ValueError("--frames2 and --camera2 go together")
        if not 0 <= min_labelled <= 100:
            raise ValueError(f"--min-labelled {min_labelled}: expected a percentage in 0..100")
        config = LabelConfig(
            max_gap_s=max_gap_ms / 1000,
            sync_tol_s=sync_tol_ms / 1000,
            max_dropout_frames=max_dropout_frames,
            time_offset_s=time_offset_ms / 1000,
            fps=fps,
            rule=rule,
            estimate_offset=estimate_offset,
            max_offset_s=max_offset_ms / 1000,
            min_labelled=min_labelled / 100,
            container_times=container_times,
        )
        if report_dir is not None:  # now, before the labelling, not after it
            from gripstate.groundtruth.qa import check_report_folder

            check_report_folder(report_dir, overwrite)
        ds = load_dataset(dataset)
        layout = load_layout(tags, ds.hand)
        layout.require_calibrated()
        cams = [load_camera(camera)] + ([load_camera(camera2)] if camera2 else [])
        paths = [frames] + ([frames2] if frames2 else [])
        sources = [
            discover_frames(
                p, ds.grasp_ids, config.fps, config.time_offset_s, config.container_times
            )
            for p in paths
        ]
        overlays = [_parse_overlay(o, ds.grasp_ids, SESSION) for o in overlay]
        total = sum(len(s.files) for src in sources for s in src.values() if s.files) or None
        try:
            with Progress(console=console, transient=True) as progress:
                task = progress.add_task("frames", total=total)
                frame, report = label_dataset(
                    ds, sources, cams, layout, config, on_frame=lambda: progress.advance(task)
                )
        except LabelError as e:
            if report_dir is not None and e.report is not None:
                _write_report(report_dir, e.report, layout, cams, sources, overlays)
            raise
        write_labelled(
            ds, frame, report, out, cams, layout, config, [str(p) for p in paths], overwrite
        )
        if report_dir is not None:
            _write_report(report_dir, report, layout, cams, sources, overlays)
    summary = report.summary()
    rate = f"{report.frame_rate_hz:.1f} Hz" if report.frame_rate_hz else "unknown rate"
    extra = ""
    if summary["frames_unreadable"] or summary["frames_dropped"]:
        extra = (
            f", {summary['frames_unreadable']} unreadable and {summary['frames_dropped']} "
            "dropped frames counted as missing"
        )
    console.print(
        f"[green]{out}[/]: {len(report.per_grasp)} grasps"
        + (" (one recording per camera, split by the sensor recording)" if report.session else "")
        + f", frames at {rate}, {100 * report.labelled_fraction:.1f}% of joint values labelled "
        f"(rule {config.rule}){extra}"
    )
    if report.clock_offset is not None:
        o = report.clock_offset
        console.print(
            f"clock offset (t_sensor = t_camera + offset): {1000 * o['total_offset_s']:.1f} ms "
            f"(estimated {1000 * o['offset_s']:.1f} ms from the motion of {o['fits']} finger "
            f"series; fit 1-R^2 {o['cost']:.2g}, at 0 ms {o['cost_at_zero']:.2g})"
        )
    for w in report.warnings:
        console.print(f"[yellow]warning:[/] {w}", highlight=False)


def _parse_overlay(spec: str, grasp_ids: list[str], session: str) -> tuple[str, int]:
    grasp, _, index = spec.rpartition(":")
    try:
        i = int(index)
    except ValueError:
        raise ValueError(f"--overlay {spec!r}: expected 'GRASP:INDEX' or 'INDEX'") from None
    if not grasp:
        grasp = grasp_ids[0] if len(grasp_ids) == 1 else session
    elif grasp not in grasp_ids:
        raise ValueError(f"--overlay {spec!r}: grasp {grasp!r} is not in the dataset")
    return grasp, i


def _write_report(folder, report, layout, cams, sources, overlays) -> None:  # noqa: ANN001
    from gripstate.groundtruth.qa import write_label_report

    files = write_label_report(folder, report, layout, cams, sources, overlays)
    console.print(f"[green]{folder}[/]: QA report ({len(files)} files)")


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
        save_layout(
            default_layout(ROBOTIQ_3F, tag_size_mm / 1000), out, overwrite, replace_calibrated=False
        )
    console.print(f"[green]{out}[/]: default layout for {ROBOTIQ_3F.name}, offsets uncalibrated")


#: The PNG ``Software`` text of a printable tag image: how an earlier one is known.
TAG_PNG_SOFTWARE = "gripstate tags render"
#: Highest --dpi of the tag PNGs (a photo printer's 4800 dpi, with room).
MAX_TAG_DPI = 10000


def _is_tag_png(path: Path) -> bool:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return im.format == "PNG" and im.info.get("Software") == TAG_PNG_SOFTWARE
    except OSError:
        return False


@tags_app.command("render")
def tags_render(
    out: Path = typer.Option(
        ..., "--out", help="sheet.pdf: a printable sheet; else a folder of PNGs."
    ),
    tags: Path | None = typer.Option(None, "--tags", help="Layout (default: tags init's)."),
    dpi: int = typer.Option(600, help="Printer resolution of the PNGs, dots per inch."),
    page: str = typer.Option("a4", help="Page of the PDF sheet: a4 or letter."),
    overwrite: bool = typer.Option(False, help="Replace an existing PDF or tag images."),
) -> None:
    """Printable tags: a PDF sheet at exact size (ids, scale bar, cut marks) or one PNG per tag."""
    from gripstate.groundtruth.apriltag import default_layout, load_layout
    from gripstate.hand import ROBOTIQ_3F

    with user_errors():  # the ground-truth errors are ValueErrors
        layout = load_layout(tags, ROBOTIQ_3F) if tags else default_layout(ROBOTIQ_3F)
        if out.suffix.lower() == ".pdf":
            from gripstate.groundtruth.sheet import save_tag_sheet

            save_tag_sheet(layout, out, page, overwrite)
            console.print(
                f"[green]{out}[/]: {len(layout.tags)} tags on one {page} page; print at 100 % "
                "(actual size) and check the 50 mm scale bar"
            )
            return

        if dpi < 72:
            raise ValueError(f"--dpi {dpi}: expected at least 72")

        def png(t) -> Path:  # noqa: ANN001 - a layout tag
            where = "palm" if t.finger is None else f"{t.finger}{'palm' if t.link == 0 else t.link}"
            return out / f"tag36h11_{t.id:03d}_{where}_{layout.size_of(t.id) * 1000:g}mm.png"

        if out.exists() and not out.is_dir():
            raise ValueError(f"{out}: exists and is not a folder (a folder of PNGs, or sheet.pdf)")
        if dpi > MAX_TAG_DPI:
            raise ValueError(f"--dpi {dpi}: expected at most {MAX_TAG_DPI} (a printer's)")
        there = [png(t) for t in layout.tags if png(t).exists()]
        if there and not overwrite:  # the tag images of an earlier run, or files of that name
            raise ValueError(
                f"{there[0]}: already exists ({len(there)} of the {len(layout.tags)} tag images "
                "are there; pass --overwrite to replace them)"
            )
        theirs = [p for p in there if not _is_tag_png(p)]
        if theirs:  # a file of the same name that tags render did not write
            raise ValueError(
                f"{theirs[0]}: exists and is not a tag image gripstate wrote; refusing to "
                "replace it (nothing was changed: choose another --out)"
            )
        out.mkdir(parents=True, exist_ok=True)
        from PIL.PngImagePlugin import PngInfo

        info = PngInfo()
        info.add_text("Software", TAG_PNG_SOFTWARE)
        with sigterm_interrupts():  # no half-written temporary file on SIGTERM
            _write_tag_pngs(layout, png, dpi, info)
    printed = 8 * _px_per_bit(layout.size_of(layout.tags[-1].id), dpi) / dpi * 25.4
    console.print(
        f"[green]{out}[/]: {len(layout.tags)} tags; print at {dpi} dpi, no scaling (black "
        f"square {printed:.2f} mm for the last one, a whole number of dots; for the exact size "
        "use --out sheet.pdf)"
    )


def _px_per_bit(size_m: float, dpi: int) -> int:
    """Printer dots per tag bit of a tag whose black square is ``size_m`` (8 bits across)."""
    return max(1, round(size_m / 0.0254 * dpi / 8))


def _write_tag_pngs(layout, png, dpi: int, info) -> None:  # noqa: ANN001
    from PIL import Image

    from gripstate.dataset.io import atomic_output
    from gripstate.groundtruth.apriltag import tag_image

    for t in layout.tags:
        img = tag_image(t.id, px_per_bit=_px_per_bit(layout.size_of(t.id), dpi), margin_bits=1)
        with atomic_output(png(t)) as tmp:  # PNG pHYs keeps the print size
            Image.fromarray(img).save(tmp, format="PNG", dpi=(dpi, dpi), pnginfo=info)


@tags_app.command("calibrate")
def tags_calibrate(
    frames: Path = typer.Option(
        ..., "--frames", help="Camera 1 at the known pose: a folder of images or a video."
    ),
    camera: Path = typer.Option(..., "--camera", help="Camera 1 calibration JSON."),
    tags: Path = typer.Option(..., "--tags", help="Tag layout to calibrate."),
    out: Path = typer.Option(..., "--out", help="Calibrated layout JSON to write."),
    pose_deg: list[str] = typer.Option(
        ["0,0,0"],
        help="Known joint angles, deg, F&H convention: '3,0,-3' for every finger, or "
        "'A:3,0,-3' for one (repeatable).",
    ),
    frames2: Path | None = typer.Option(None, "--frames2", help="Camera 2 images or video."),
    camera2: Path | None = typer.Option(None, "--camera2", help="Camera 2 calibration JSON."),
    overwrite: bool = typer.Option(False, help="Replace an existing file."),
) -> None:
    """Calibrate each tag's offset on its link from images of the hand at a known pose."""
    import numpy as np

    from gripstate.groundtruth.angles import calibrate_offsets, estimate_camera_rotations
    from gripstate.groundtruth.apriltag import load_layout, make_detector, observe_tags, save_layout
    from gripstate.groundtruth.camera import load_camera, read_images
    from gripstate.groundtruth.label import FrameSequence, discover_frames, pair_frames
    from gripstate.hand import ROBOTIQ_3F

    with user_errors():  # the ground-truth errors are ValueErrors
        if (frames2 is None) != (camera2 is None):
            raise ValueError("--frames2 and --camera2 go together")
        layout = load_layout(tags, ROBOTIQ_3F)
        hand = layout.hand
        q = _parse_pose(pose_deg, hand)
        cams = [load_camera(camera)] + ([load_camera(camera2)] if camera2 else [])
        det = make_detector()
        per_cam: list[tuple[np.ndarray, list]] = []
        timed = True
        for folder, cam in zip([frames] + ([frames2] if frames2 else []), cams, strict=True):
            try:  # images named with times, a frames.csv or a video: frames with times
                seq = next(iter(discover_frames(folder, ["known"]).values()))
            except ValueError:  # a plain folder of images: their order
                seq = FrameSequence(str(folder))
                timed = False
            if seq.files is None and seq.video is None:
                names = [n for n, _ in read_images(folder)]
                seq = FrameSequence(str(folder), t_s=np.arange(len(names), dtype=float),
                                    files=[Path(n) for n in names])  # fmt: skip
            ts, obs, unread = [], [], 0
            for t, img, name in seq.frames():
                if img is None:
                    unread += 1
                    continue
                ts.append(t)
                obs.append(observe_tags(img, cam, layout, det, source=name))
            if not obs:
                raise ValueError(f"{folder}: no readable frame ({unread} could not be decoded)")
            per_cam.append((np.asarray(ts), obs))
        if len(per_cam) == 1:
            frames_obs = [[o] for o in per_cam[0][1]]
        elif timed:
            (ta, oa), (tb, ob) = per_cam
            tol = 0.5 * float(np.median(np.diff(ta))) if len(ta) > 1 else 1 / 60
            pairs = [(i, k) for i, k in pair_frames(ta, tb, tol) if i is not None and k is not None]
            if not pairs:
                raise ValueError(
                    f"{frames} and {frames2}: no two frames of the two cameras are within "
                    f"{1000 * tol:.1f} ms of each other; record both cameras at the same time"
                )
            frames_obs = [[oa[i], ob[k]] for i, k in pairs]
        else:
            na, nb = len(per_cam[0][1]), len(per_cam[1][1])
            if na != nb:
                raise ValueError(
                    f"{frames} has {na} frames and {frames2} has {nb}: without frame times the "
                    "two cameras' images are paired by name order, so take the same number with "
                    "both, or name them '<anything>_t<seconds>.png', or give videos"
                )
            frames_obs = [[a, b] for a, b in zip(per_cam[0][1], per_cam[1][1], strict=True)]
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

    from gripstate.dataset.schema import JOINT_LIMIT_MARGIN_RAD

    q = np.zeros((hand.n_fingers, hand.n_joints))
    # (F, J) deg, with the dataset contract's margin beyond the limits (a protractor's -0.3)
    margin = np.degrees(JOINT_LIMIT_MARGIN_RAD)
    lo = np.degrees(hand.lower_rad()) - margin
    hi = np.degrees(hand.upper_rad()) + margin
    given: set[str] = set()
    for spec in specs:
        finger, _, values = spec.rpartition(":")
        try:
            v = [float(x) for x in values.split(",")]
        except ValueError:
            raise ValueError(f"--pose-deg {spec!r}: expected numbers like '3,0,-3'") from None
        if len(v) != hand.n_joints:
            raise ValueError(f"--pose-deg {spec!r}: expected {hand.n_joints} angles")
        if not np.isfinite(v).all():
            raise ValueError(f"--pose-deg {spec!r}: expected finite angles")
        name = hand.finger(finger.strip()).name if finger else "*"
        if name in given:
            raise ValueError(f"--pose-deg {spec!r}: finger {name} is given twice")
        given.add(name)
        rows = [hand.finger_names.index(name)] if finger else list(range(hand.n_fingers))
        for i in rows:
            q[i] = v
            out = np.flatnonzero((q[i] < lo[i] - 1e-9) | (q[i] > hi[i] + 1e-9))
            if out.size:
                j = int(out[0])
                raise ValueError(
                    f"--pose-deg {spec!r}: joint {j + 1} of finger {hand.finger_names[i]} is "
                    f"{q[i, j]:g} deg, beyond its limits {lo[i, j]:.1f}..{hi[i, j]:.1f} deg (with "
                    "the dataset's margin)"
                )
    return q


#: What ``render --tags`` writes at the top of its folder.
RIG_ENTRIES = frozenset(
    {"recorded", "tagcam1", "tagcam2", "truth", "truth_rows", "tagcam1.json", "tagcam2.json",
     "tags.json"}
)  # fmt: skip


def _check_rig_folder(out: Path, overwrite: bool) -> None:
    """``render --tags --out``: a new or empty folder, or with ``overwrite`` an earlier
    finished rig (only the rig's entries, and its ``tagcam1.json`` the simulator's camera);
    anything else is refused before anything is written."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    names = {p.name for p in out.iterdir()}
    if not names:
        return
    if not overwrite:
        raise ValueError(f"{out}: already exists and is not empty (pass --overwrite)")
    try:
        cam = json.loads((out / "tagcam1.json").read_text(encoding="utf-8"))
        ours = (cam.get("provenance") or {}).get("source") == "simulator"
    except (OSError, ValueError, AttributeError):
        ours = False
    others = sorted(names - RIG_ENTRIES)
    if others or not ours:
        held = f" (it holds {', '.join(others[:3])})" if others else ""
        raise ValueError(
            f"{out}: not a finished `render --tags` folder{held}; refusing to replace it "
            "(nothing was changed: choose a new --out, or move it away yourself)"
        )


def render_tag_rig(
    out: Path,
    config: object,
    grasps: list[str | int] | None,
    params: object,
    max_frames: int | None = None,
    overwrite: bool = False,
) -> dict:
    """``gripstate render --tags``: the simulated AprilTag rig, ready for ``label``.

    Renders the grasps (:func:`gripstate.sim.tagged.render_tagged_experiment`), then writes
    ``tagcam1.json`` / ``tagcam2.json`` (the simulator's cameras: intrinsics, no distortion,
    extrinsics) and ``tags.json``: the layout with its offsets calibrated from frame 0 of the
    first grasp at the simulator's joint angles there (the paper's known-pose calibration with a
    perfect protractor). Tags not seen in that frame are left out of the layout (listed).
    A render that fails (or is stopped) in a new or empty folder leaves nothing behind.
    """
    _check_rig_folder(out, overwrite)
    fresh = not out.exists() or not any(out.iterdir())  # a failure then leaves nothing behind
    try:
        return _render_tag_rig(out, config, grasps, params, max_frames)
    except BaseException:
        if fresh and out.is_dir():
            import shutil

            for entry in out.iterdir():
                if entry.name in RIG_ENTRIES and entry.is_dir():
                    shutil.rmtree(entry)
                elif entry.name in RIG_ENTRIES:
                    entry.unlink()
            if not any(out.iterdir()):
                out.rmdir()
        raise


def _render_tag_rig(out: Path, config: object, grasps, params, max_frames) -> dict:  # noqa: ANN001
    import cv2
    import numpy as np

    from gripstate.groundtruth.angles import calibrate_offsets
    from gripstate.groundtruth.apriltag import (
        layout_from_tags,
        make_detector,
        observe_tags,
        save_layout,
    )
    from gripstate.groundtruth.camera import Camera, save_camera
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.sim.tagged import CAMERAS, render_tagged_experiment, tag_ids

    info = render_tagged_experiment(out, config, params, grasps, max_frames=max_frames)
    cams = []
    for name in CAMERAS:
        m = info["cameras"][name]
        cam = Camera(
            m["K"], np.zeros(5), m["image_size"], m["R_world_camera"], m["t_world_camera_m"],
            name=name, provenance={"source": "simulator"},
        )  # fmt: skip
        save_camera(cam, out / f"{name}.json", overwrite=True)
        cams.append(cam)
    hand = ROBOTIQ_3F
    layout = layout_from_tags(hand, tag_ids(hand), params.tag_size_m, source=str(out / "tags.json"))
    g0 = info["grasps"][0]
    det = make_detector()
    frame = []
    for name, cam in zip(CAMERAS, cams, strict=True):
        video = info["videos"][g0][name]
        cap = cv2.VideoCapture(str(video))
        ok, img = cap.read()
        cap.release()
        if not ok:
            raise ValueError(f"{video}: cannot read its first frame")
        frame.append(observe_tags(img, cam, layout, det, source=str(video)))
    seen = {i for o in frame for i in o}
    left_out = sorted(t.id for t in layout.tags if t.id not in seen)
    from dataclasses import replace as _replace

    layout = _replace(layout, tags=tuple(t for t in layout.tags if t.id in seen))
    q0 = np.asarray(info["first_frame"][g0][1])
    calibrated = calibrate_offsets(layout, [frame], cams, q0)
    calibrated.calibration["source"] = f"frame 0 of {g0} at the simulator's joint angles"
    calibrated.calibration["tags_left_out"] = left_out
    save_layout(calibrated, out / "tags.json", overwrite=True)
    info["tags_left_out"] = left_out
    return info


def render_tags_command(  # noqa: ANN001 - the render command's options, passed through
    out, cfg, grasp, fps, width, height, exposure_ms, noise, codec, max_frames, overwrite
) -> None:
    """``gripstate render --tags`` (called from the render command with its options)."""
    from gripstate.sim.render import check_image_size
    from gripstate.sim.tagged import TagRigParams

    check_image_size(width, height)
    params = TagRigParams(width=width, height=height, fps=fps, exposure_s=exposure_ms / 1000,
                          noise_grey=noise, codec=codec)  # fmt: skip
    which = [int(g) if g.isdigit() else g for g in grasp.split(",")] if grasp != "all" else None
    try:
        with sigterm_interrupts():  # stopped by SIGTERM: cleaned up like Ctrl-C
            info = render_tag_rig(out, cfg, which, params, max_frames, overwrite)
    except ValueError as e:
        if "calibration at the known pose" not in str(e) or width * height >= 1280 * 720:
            raise
        raise ValueError(  # at a small image the tags are too few pixels to detect
            f"{e} (at {width}x{height} px the tags may be too small to detect: try --width "
            "1280 --height 720)"
        ) from None
    left = info["tags_left_out"]
    left = f"; tags not seen at calibration: {left}" if left else ""
    console.print(
        f"[green]{out}[/]: {len(info['grasps'])} grasps rendered by tagcam1 and tagcam2 "
        f"({width}x{height}, {fps:g} fps, {codec}){left}. Label with: gripstate label "
        f"{out}/recorded --frames {out}/tagcam1 --camera {out}/tagcam1.json --frames2 "
        f"{out}/tagcam2 --camera2 {out}/tagcam2.json --tags {out}/tags.json --out labelled"
    )


def register(app: typer.Typer) -> None:
    app.command()(calibrate)
    app.command()(label)
    app.add_typer(tags_app, name="tags")
