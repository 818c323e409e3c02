"""Label a recording: camera frames -> per-frame joint angles -> the dataset's sensor rows.

Pipeline per grasp:

1. frames of each camera (:func:`discover_frames`): a folder of PNG/JPG with the time in the
   file name, a folder with ``frames.csv`` (``file``, ``t`` and optionally ``grasp``), or a
   video file with a frame rate. Times are seconds since the grasp started, on the clock of
   the dataset's ``t`` column (``time_offset_s`` shifts them: camera latency, clock offset);
2. tags detected and posed in every frame (:func:`observe_sequence`);
3. frames of two cameras paired when their times differ by at most ``sync_tol_s`` and fused
   (:func:`frame_angles`); an unpaired frame counts alone. Result: ``t (M,)``, ``q (M, F, J)``;
4. a finger's ground truth ends at its first occlusion (:func:`end_at_first_occlusion`), as in
   the seed paper: from the first frame in which any of its measurable joints is unseen, all of
   its joints are NaN;
5. the frame angles are interpolated onto the 50 Hz sensor rows (:func:`align_to_rows`).

:func:`label_dataset` runs it over a whole dataset; :func:`write_labelled` writes the result
with :func:`gripstate.dataset.write_dataset` and its provenance (calibrations, tag layout,
settings, versions, per-grasp counts).
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gripstate.dataset import Dataset, DatasetError, DatasetMetadata, write_dataset
from gripstate.dataset.align import align_to_rows
from gripstate.dataset.schema import GRASP, TIME
from gripstate.groundtruth.angles import (
    camera_rotations,
    estimate_camera_rotations,
    fused_joint_angles,
)
from gripstate.groundtruth.apriltag import TagLayout, TagObservation, make_detector
from gripstate.groundtruth.apriltag import observe_tags as _observe_tags
from gripstate.groundtruth.camera import IMAGE_SUFFIXES, Camera

__all__ = [
    "VIDEO_SUFFIXES",
    "FRAMES_CSV",
    "FrameError",
    "FrameSequence",
    "LabelConfig",
    "discover_frames",
    "observe_sequence",
    "pair_frames",
    "frame_angles",
    "measurable_joints",
    "end_at_first_occlusion",
    "align_to_rows",
    "label_dataset",
    "write_labelled",
]

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm")
FRAMES_CSV = "frames.csv"
_TIME_IN_NAME = re.compile(r"(?:^|[_\-.])t(?P<t>[-+]?\d+(?:\.\d+)?)$")


class FrameError(ValueError):
    """Frames cannot be found, read or timed; the message names the file or folder."""


# ---- frame sources --------------------------------------------------------------------------
@dataclass
class FrameSequence:
    """The frames of one camera during one grasp.

    Either ``files`` with ``t_s`` (one time per file, strictly increasing) or ``video`` with
    ``fps`` (frame i at ``t0_s + i / fps``). Times are seconds on the dataset's clock.
    """

    source: str
    t_s: np.ndarray | None = None
    files: list[Path] | None = None
    video: Path | None = None
    fps: float | None = None
    t0_s: float = 0.0

    def frames(self) -> Iterator[tuple[float, np.ndarray, str]]:
        """Yield ``(t_s, image (H, W[, 3]) uint8, name)`` in time order."""
        import cv2

        if self.files is not None:
            assert self.t_s is not None
            for t, f in zip(self.t_s, self.files, strict=True):
                img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
                if img is None:
                    raise FrameError(f"{f}: cannot read the image")
                yield float(t), img, str(f)
            return
        assert self.video is not None and self.fps is not None
        cap = cv2.VideoCapture(str(self.video))
        if not cap.isOpened():
            raise FrameError(f"{self.video}: cannot open the video")
        try:
            i = 0
            while True:
                ok, img = cap.read()
                if not ok:
                    break
                yield self.t0_s + i / self.fps, img, f"{self.video}#{i}"
                i += 1
        finally:
            cap.release()

    def describe(self) -> dict[str, Any]:
        if self.files is not None:
            assert self.t_s is not None
            return {
                "source": self.source,
                "kind": "images",
                "frames": len(self.files),
                "t_first_s": float(self.t_s[0]),
                "t_last_s": float(self.t_s[-1]),
            }
        return {"source": self.source, "kind": "video", "fps": self.fps, "t0_s": self.t0_s}


def _time_from_name(path: Path) -> float | None:
    stem = path.stem
    try:
        return float(stem)
    except ValueError:
        pass
    m = _TIME_IN_NAME.search(stem)
    return float(m.group("t")) if m else None


def _image_sequence(
    files: list[Path], times: list[float] | None, source: str, fps: float | None, offset: float
) -> FrameSequence:
    if not files:
        raise FrameError(f"{source}: no frames")
    if times is None:
        parsed = [_time_from_name(f) for f in files]
        if all(t is not None for t in parsed):
            times = [float(t) for t in parsed if t is not None]
        elif fps is not None:
            files = sorted(files)
            times = [i / fps for i in range(len(files))]
        else:
            bad = next(f for f, t in zip(files, parsed, strict=True) if t is None)
            raise FrameError(
                f"{bad}: no time in the file name; name frames '<anything>_t<seconds>.png' "
                f"(e.g. cam1_t0.0333.png), list them in {FRAMES_CSV} (file,t) or pass --fps"
            )
    order = np.argsort(times, kind="stable")
    t = np.asarray(times, np.float64)[order] + offset
    files = [files[i] for i in order]
    if not np.all(np.isfinite(t)):
        raise FrameError(f"{source}: frame times must be finite")
    dup = np.flatnonzero(np.diff(t) <= 0)
    if dup.size:
        i = int(dup[0])
        raise FrameError(
            f"{source}: frames {files[i].name} and {files[i + 1].name} have the same time "
            f"{t[i]:.6f} s; times must be strictly increasing"
        )
    return FrameSequence(source, t_s=t, files=files)


def _read_frames_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise FrameError(f"{path}: empty; expected columns 'file', 't' (and optionally 'grasp')")
    for col in ("file", "t"):
        if col not in rows[0]:
            raise FrameError(f"{path}: missing column {col!r}; has {list(rows[0])}")
    return rows


def _video_sequence(path: Path, fps: float | None, offset: float) -> FrameSequence:
    import cv2

    if fps is None:
        cap = cv2.VideoCapture(str(path))
        ok = cap.isOpened()
        fps = float(cap.get(cv2.CAP_PROP_FPS)) if ok else 0.0
        cap.release()
        if not ok:
            raise FrameError(f"{path}: cannot open the video")
        if not (math.isfinite(fps) and fps > 0):
            raise FrameError(f"{path}: the video has no frame rate; pass --fps")
    return FrameSequence(str(path), video=path, fps=float(fps), t0_s=offset)


def discover_frames(
    path: str | os.PathLike[str],
    grasp_ids: Sequence[str],
    fps: float | None = None,
    time_offset_s: float = 0.0,
) -> dict[str, FrameSequence]:
    """Find one camera's frames for the grasps of a dataset.

    Layouts accepted (checked in this order):

    * ``path`` is a video file: the frames of the only grasp (the dataset must have one);
    * ``path/frames.csv`` with columns ``file``, ``t`` (s) and optionally ``grasp``;
    * ``path/<grasp id>/`` folders of images or ``path/<grasp id>.<video>`` files;
    * ``path`` is a folder of images: the only grasp.

    Image times come from ``frames.csv``, else the file names (``..._t<seconds>.png`` or
    ``<seconds>.png``), else ``fps`` (sorted names, first frame at 0 s). ``time_offset_s`` is
    added to every time. Grasps without frames are absent from the result.
    """
    path = Path(path)
    grasps = list(grasp_ids)
    if not path.exists():
        raise FrameError(f"{path}: no such frames folder or video")

    def only_grasp(what: str) -> str:
        if len(grasps) != 1:
            raise FrameError(
                f"{path}: {what} holds frames of one grasp, but the dataset has {len(grasps)} "
                f"grasps; use one sub-folder or video per grasp id, or a {FRAMES_CSV} with a "
                "'grasp' column"
            )
        return grasps[0]

    if path.is_file():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise FrameError(f"{path}: not a video ({', '.join(VIDEO_SUFFIXES)}) or a folder")
        return {only_grasp("a video"): _video_sequence(path, fps, time_offset_s)}
    table = path / FRAMES_CSV
    if table.is_file():
        rows = _read_frames_csv(table)
        groups: dict[str, list[tuple[Path, float]]] = {}
        for n, row in enumerate(rows, start=2):
            try:
                t = float(row["t"])
            except (TypeError, ValueError):
                raise FrameError(
                    f"{table}: line {n}: column 't' is {row['t']!r}, not a number"
                ) from None
            g = row.get("grasp") or only_grasp(f"{FRAMES_CSV} without a 'grasp' column")
            f = path / row["file"]
            if not f.is_file():
                raise FrameError(f"{table}: line {n}: no such file {f}")
            groups.setdefault(str(g), []).append((f, t))
        unknown = sorted(set(groups) - set(grasps))
        if unknown:
            raise FrameError(f"{table}: grasp ids {unknown[:5]} are not in the dataset")
        return {
            g: _image_sequence(
                [f for f, _ in v], [t for _, t in v], f"{table} (grasp {g})", None, time_offset_s
            )
            for g, v in groups.items()
        }
    out = {}
    for g in grasps:
        sub = path / g
        if sub.is_dir():
            files = sorted(p for p in sub.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            out[g] = _image_sequence(files, None, str(sub), fps, time_offset_s)
            continue
        for ext in VIDEO_SUFFIXES:
            v = path / f"{g}{ext}"
            if v.is_file():
                out[g] = _video_sequence(v, fps, time_offset_s)
                break
    if out:
        return out
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise FrameError(
            f"{path}: found no frames: no {FRAMES_CSV}, no sub-folder or video named after a "
            f"grasp id (e.g. {grasps[0] if grasps else '?'}), and no images"
        )
    return {
        only_grasp("a flat folder of images"): _image_sequence(
            files, None, str(path), fps, time_offset_s
        )
    }


# ---- per-frame angles -----------------------------------------------------------------------
def observe_sequence(
    seq: FrameSequence,
    camera: Camera,
    layout: TagLayout,
    detector: Any = None,
    on_frame: Callable[[], None] | None = None,
) -> tuple[np.ndarray, list[dict[int, TagObservation]]]:
    """Tags in every frame of ``seq``: ``(t_s (M,), [tag id -> observation] * M)``."""
    detector = detector if detector is not None else make_detector()
    ts, obs = [], []
    for t, img, name in seq.frames():
        ts.append(t)
        obs.append(_observe_tags(img, camera, layout, detector, source=name))
        if on_frame is not None:
            on_frame()
    return np.asarray(ts, np.float64), obs


def pair_frames(
    t_a: np.ndarray, t_b: np.ndarray, tol_s: float
) -> list[tuple[int | None, int | None]]:
    """Match two cameras' frames one-to-one when their times differ by at most ``tol_s``.

    Greedy by time difference (closest pairs first). Returns ``(i_a, i_b)`` pairs sorted by
    time, with ``None`` for a frame that has no partner.
    """
    cand = []
    for i, t in enumerate(t_a):
        j = int(np.searchsorted(t_b, t))
        for k in (j - 1, j):
            if 0 <= k < len(t_b) and abs(t_b[k] - t) <= tol_s:
                cand.append((abs(t_b[k] - t), i, k))
    used_a: set[int] = set()
    used_b: set[int] = set()
    pairs: list[tuple[int | None, int | None]] = []
    for _, i, k in sorted(cand):
        if i not in used_a and k not in used_b:
            used_a.add(i)
            used_b.add(k)
            pairs.append((i, k))
    pairs += [(i, None) for i in range(len(t_a)) if i not in used_a]
    pairs += [(None, k) for k in range(len(t_b)) if k not in used_b]

    def when(p: tuple[int | None, int | None]) -> float:
        ts = [t_a[p[0]]] if p[0] is not None else []
        ts += [t_b[p[1]]] if p[1] is not None else []
        return float(np.mean(ts))

    return sorted(pairs, key=when)


def frame_angles(
    recordings: Sequence[tuple[np.ndarray, list[dict[int, TagObservation]]]],
    cameras: Sequence[Camera],
    layout: TagLayout,
    sync_tol_s: float,
    R_world_cameras: Sequence[np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles per frame from one or two cameras' observations.

    Args:
        recordings: per camera, ``(t_s (M_c,), observations)`` from :func:`observe_sequence`.
        cameras: the cameras, same order.
        layout: tag layout with calibrated offsets.
        sync_tol_s: two frames closer than this are one fused frame (at their mean time).
        R_world_cameras: camera rotations (default: extrinsics, see ``camera_rotations``).
    Returns:
        ``t_s (M,)`` strictly increasing and ``q (M, F, J)`` radians, NaN where unseen.
    """
    hand = layout.hand
    if len(recordings) == 1:
        t, obs = recordings[0]
        R = R_world_cameras or camera_rotations(cameras)
        q = [fused_joint_angles([o], cameras, layout, R) for o in obs]
        return t, (np.stack(q) if q else np.empty((0, hand.n_fingers, hand.n_joints)))
    if len(recordings) != 2:
        raise ValueError(f"frame_angles: expected 1 or 2 cameras, got {len(recordings)}")
    (ta, oa), (tb, ob) = recordings
    pairs = pair_frames(ta, tb, sync_tol_s)
    R = R_world_cameras
    if R is None:
        synced = [[oa[i], ob[k]] for i, k in pairs if i is not None and k is not None]
        R = estimate_camera_rotations(synced, cameras)
    ts, qs = [], []
    for i, k in pairs:
        frame = [oa[i] if i is not None else {}, ob[k] if k is not None else {}]
        times = ([ta[i]] if i is not None else []) + ([tb[k]] if k is not None else [])
        ts.append(float(np.mean(times)))
        qs.append(fused_joint_angles(frame, cameras, layout, R))
    t = np.asarray(ts)
    keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
    q = np.stack(qs) if qs else np.empty((0, hand.n_fingers, hand.n_joints))
    return t[keep], q[keep]


def measurable_joints(layout: TagLayout) -> np.ndarray:
    """(F, J) bool: joints whose two links both carry a tag in ``layout``."""
    hand = layout.hand
    out = np.zeros((hand.n_fingers, hand.n_joints), bool)
    for i, f in enumerate(hand.fingers):
        for k in range(1, f.n_joints + 1):
            out[i, k - 1] = bool(layout.link_tags(f.name, k - 1)) and bool(
                layout.link_tags(f.name, k)
            )
    return out


def end_at_first_occlusion(
    q: np.ndarray, measurable: np.ndarray | None = None, max_dropout_frames: int = 0
) -> np.ndarray:
    """A finger's ground truth ends where it is first occluded (seed paper, section IV).

    A finger is *seen* in a frame when all its measurable joints are finite. Before its first
    seen frame, and in every unseen frame, its joints are NaN. Its sequence ends at the first
    run of more than ``max_dropout_frames`` consecutive unseen frames after the first seen one
    (default 0: the first unseen frame): NaN from the start of that run to the end.

    Args:
        q: (M, F, J) joint angles per frame, NaN where unseen.
        measurable: (F, J) bool, joints the layout can measure (default: all).
        max_dropout_frames: unseen frames tolerated inside a sequence (left NaN).
    Returns:
        (M, F, J) copy with the ends applied.
    """
    q = np.array(q, dtype=np.float64, copy=True)
    M, F, J = q.shape
    meas = np.ones((F, J), bool) if measurable is None else np.asarray(measurable, bool)
    for f in range(F):
        if not meas[f].any():
            q[:, f] = np.nan
            continue
        seen = np.all(np.isfinite(q[:, f][:, meas[f]]), axis=1)  # (M,)
        q[~seen, f] = np.nan
        idx = np.flatnonzero(seen)
        if idx.size == 0:
            continue
        run = 0
        for m in range(idx[0], M):
            run = 0 if seen[m] else run + 1
            if run > max_dropout_frames:
                q[m - run + 1 :, f] = np.nan
                break
    return q


# ---- whole datasets -------------------------------------------------------------------------
@dataclass
class LabelConfig:
    """Settings of :func:`label_dataset`, stored in the labelled dataset's provenance.

    Attributes:
        max_gap_s: longest frame interval interpolated across (default 1.5 frames at 30 Hz).
        sync_tol_s: largest time difference of two cameras' frames fused as one (half a frame).
        max_dropout_frames: unseen frames tolerated before a finger's sequence ends (0 = paper).
        time_offset_s: added to every frame time (camera latency / clock offset), seconds.
        fps: frame rate for videos without one and for image names without times.
    """

    max_gap_s: float = 0.05
    sync_tol_s: float = 1 / 60
    max_dropout_frames: int = 0
    time_offset_s: float = 0.0
    fps: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_gap_s) and self.max_gap_s > 0):
            raise ValueError(
                f"max_gap_s must be a positive number of seconds, got {self.max_gap_s}"
            )
        if not (math.isfinite(self.sync_tol_s) and self.sync_tol_s >= 0):
            raise ValueError(f"sync_tol_s must be >= 0 seconds, got {self.sync_tol_s}")
        if not (isinstance(self.max_dropout_frames, int) and self.max_dropout_frames >= 0):
            raise ValueError("max_dropout_frames must be an integer >= 0")
        if not math.isfinite(self.time_offset_s):
            raise ValueError("time_offset_s must be finite")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {self.fps}")


@dataclass
class LabelReport:
    """What labelling found: per grasp frame counts and labelled fractions, the frame rate."""

    per_grasp: dict[str, dict[str, Any]] = field(default_factory=dict)
    frame_rate_hz: float | None = None
    camera_rotations: list[list[list[float]]] | None = None


def label_dataset(
    dataset: Dataset,
    sources: Sequence[dict[str, FrameSequence]],
    cameras: Sequence[Camera],
    layout: TagLayout,
    config: LabelConfig | None = None,
    on_frame: Callable[[], None] | None = None,
) -> tuple[pd.DataFrame, LabelReport]:
    """Ground-truth joint angles for every sensor row of ``dataset``.

    Args:
        dataset: the recording (its ``q`` columns, if any, are replaced).
        sources: per camera, grasp id -> frames (from :func:`discover_frames`).
        cameras: the cameras, same order.
        layout: tag layout with calibrated offsets; its hand must be the dataset's.
        config: alignment settings.
        on_frame: called after each frame is processed (progress).
    Returns:
        the table with ``q`` columns filled (NaN where not observed) and a :class:`LabelReport`.
    """
    config = config or LabelConfig()
    hand = dataset.hand
    if layout.hand.to_dict() != hand.to_dict():
        raise DatasetError(
            f"{layout.source}: the tag layout is for hand {layout.hand.name!r}, the dataset "
            f"{dataset.source} for {hand.name!r}"
        )
    if len(sources) != len(cameras) or not 1 <= len(cameras) <= 2:
        raise ValueError("label_dataset: give one or two cameras, each with its frames")
    meas = measurable_joints(layout)
    detector = make_detector()
    frame = dataset.frame.copy()
    q_cols = hand.q_columns
    for c in q_cols:
        frame[c] = np.nan
    report = LabelReport()
    periods: list[np.ndarray] = []
    recordings: dict[str, list[tuple[np.ndarray, list[dict[int, TagObservation]]]]] = {}
    empty: tuple[np.ndarray, list[dict[int, TagObservation]]] = (np.empty(0), [])
    for g in dataset.grasp_ids:
        if any(g in s for s in sources):  # a camera without frames of this grasp counts as blind
            recordings[g] = [
                observe_sequence(s[g], cam, layout, detector, on_frame) if g in s else empty
                for s, cam in zip(sources, cameras, strict=True)
            ]
    R = None
    if len(cameras) == 2 and not all(c.has_extrinsics for c in cameras):
        synced = []
        for (ta, oa), (tb, ob) in recordings.values():
            synced += [
                [oa[i], ob[k]]
                for i, k in pair_frames(ta, tb, config.sync_tol_s)
                if i is not None and k is not None
            ]
        R = estimate_camera_rotations(synced, cameras)
    else:
        R = camera_rotations(cameras)
    report.camera_rotations = [np.asarray(r).round(9).tolist() for r in R]
    rows_of = frame.groupby(GRASP, sort=False).indices
    for g in dataset.grasp_ids:
        rows = rows_of[g]
        if g not in recordings:
            report.per_grasp[g] = {
                "frames": 0,
                "labelled_fraction": 0.0,
                "note": "no frames for this grasp",
            }
            continue
        t_f, q_f = frame_angles(recordings[g], cameras, layout, config.sync_tol_s, R)
        seen_raw = np.isfinite(q_f).all(axis=(1, 2)).mean() if len(q_f) else 0.0
        q_f = end_at_first_occlusion(q_f, meas, config.max_dropout_frames)
        if len(t_f) > 1:
            periods.append(np.diff(t_f))
        M, F, J = q_f.shape if q_f.size else (0, hand.n_fingers, hand.n_joints)
        q_rows = align_to_rows(
            t_f, q_f.reshape(M, F * J), frame[TIME].to_numpy(np.float64)[rows], config.max_gap_s
        )
        frame.loc[frame.index[rows], q_cols] = q_rows
        report.per_grasp[g] = {
            "frames": int(M),
            "frames_per_camera": [int(len(r[0])) for r in recordings[g]],
            "frames_all_joints_seen": float(seen_raw),
            "labelled_fraction": float(np.isfinite(q_rows).mean()) if len(rows) else 0.0,
            "labelled_fraction_per_finger": {
                f.name: float(np.isfinite(q_rows.reshape(-1, F, J)[:, i]).mean())
                for i, f in enumerate(hand.fingers)
            },
        }
    if periods:
        report.frame_rate_hz = float(1.0 / np.median(np.concatenate(periods)))
    return frame, report


def _versions() -> dict[str, str]:
    import cv2

    import gripstate

    return {
        "gripstate": gripstate.__version__,
        "numpy": np.__version__,
        "pandas": pd.__version__,
        "opencv": cv2.__version__,
    }


def write_labelled(
    dataset: Dataset,
    frame: pd.DataFrame,
    report: LabelReport,
    path: str | os.PathLike[str],
    cameras: Sequence[Camera],
    layout: TagLayout,
    config: LabelConfig,
    sources: Sequence[str] = (),
    overwrite: bool = False,
) -> Path:
    """Write the labelled table with its provenance (see the module docstring)."""
    meta = dataset.metadata
    had_q = all(c in dataset.frame for c in dataset.hand.q_columns)
    provenance = {
        "generator": "gripstate.groundtruth.label",
        "source_dataset": dataset.source,
        "source_provenance": meta.provenance,
        "replaced_q_columns": had_q,
        "groundtruth": {
            "method": "AprilTag 36h11 (OpenCV aruco), IPPE_SQUARE poses, edge-fit corners; "
            "joint angle = signed angle between consecutive links' x axes about their z axis",
            "cameras": [c.to_dict() for c in cameras],
            "camera_rotations_used": report.camera_rotations,
            "tag_layout": layout.to_dict(),
            "config": asdict(config),
            "frames": list(sources),
            "per_grasp": report.per_grasp,
            "frame_rate_hz": report.frame_rate_hz,
        },
        "versions": _versions(),
    }
    out_meta = DatasetMetadata(
        hand=meta.hand,
        sensor_rate_hz=meta.sensor_rate_hz,
        ground_truth_rate_hz=report.frame_rate_hz,
        units=dict(meta.units),
        provenance=provenance,
    )
    return write_dataset(frame, path, out_meta, overwrite=overwrite)
