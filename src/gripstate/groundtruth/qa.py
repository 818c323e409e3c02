"""Quality report of a labelling run: coverage over time, detections per frame, overlays.

:func:`write_label_report` writes into one folder:

* ``coverage.png``: per joint (rows) over the sensor rows of every grasp (columns, grasps in
  order, separated by lines), labelled or not;
* ``detections.csv``: one row per camera frame: grasp, camera, index, time, file, readable,
  sharpness, tags detected / observed / foreign / dropped as blurred;
* ``summary.json``: labelled fractions per grasp, finger and joint, warnings, clock offset;
* ``overlay_<camera>_<grasp>_<index>.png`` for the chosen frames: the detected tags' outlines
  and ids (green: used; red: dropped) and each used tag's axes (x red, y green, z blue,
  half a tag long), drawn with ``cv2.drawFrameAxes``.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.dataset.io import atomic_write_text
from gripstate.groundtruth.apriltag import TagLayout, detect_markers, make_detector, observe_tags
from gripstate.groundtruth.camera import Camera
from gripstate.groundtruth.label import LabelReport

__all__ = ["write_label_report", "draw_overlay", "DETECTION_COLUMNS"]

DETECTION_COLUMNS = (
    "grasp", "camera", "index", "t_s", "name", "readable", "sharpness",
    "detected", "observed", "foreign", "edge_fit_failed",
)  # fmt: skip


def _ids(v: Any) -> str:
    return " ".join(str(i) for i in v) if v else ""


def write_detections_csv(report: LabelReport, path: Path) -> Path:
    """The per-frame table (``DETECTION_COLUMNS``), written atomically."""
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(DETECTION_COLUMNS)
    counters: dict[tuple[str, int], int] = {}
    for r in report.frame_log:
        key = (r["grasp"], r["camera_index"])
        idx = counters.get(key, 0)
        counters[key] = idx + 1
        w.writerow([
            r["grasp"], r["camera"], idx, f"{r['t_s']:.6f}", r["name"], int(r["readable"]),
            f"{r.get('sharpness', float('nan')):.2f}", _ids(r.get("detected")),
            _ids(r.get("observed")), _ids(r.get("foreign")), _ids(r.get("edge_fit_failed")),
        ])  # fmt: skip
    atomic_write_text(path, buf.getvalue())
    return path


def plot_coverage(report: LabelReport, layout: TagLayout, path: Path) -> Path:
    """Labelled (dark) or not (light) per joint over every grasp's rows, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hand = layout.hand
    names = [f"{f.name}{j.name}" for f in hand.fingers for j in f.joints]
    blocks, edges, labels = [], [0], []
    for g, (_, lab) in report.coverage.items():
        blocks.append(lab.reshape(len(lab), -1).T)
        edges.append(edges[-1] + lab.shape[0])
        labels.append(g)
    img = np.concatenate(blocks, axis=1) if blocks else np.zeros((len(names), 1), bool)
    fig, ax = plt.subplots(figsize=(10, 3.2), dpi=120)
    ax.imshow(img, aspect="auto", interpolation="nearest", cmap="Greens", vmin=0, vmax=1)
    for e in edges[1:-1]:
        ax.axvline(e - 0.5, color="k", lw=0.6)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("sensor rows, grasps in order")
    mids = [(a + b) / 2 for a, b in zip(edges[:-1], edges[1:], strict=True)]
    if len(labels) <= 12:
        ax.set_xticks(mids, labels, rotation=30, ha="right", fontsize=7)
    ax.set_title(f"ground truth coverage: {100 * report.labelled_fraction:.1f}% labelled")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def draw_overlay(
    image: np.ndarray, camera: Camera, layout: TagLayout, detector: Any = None
) -> np.ndarray:
    """(H, W, 3) BGR copy of ``image`` with the tags found, their ids and used tags' axes."""
    import cv2

    detector = detector if detector is not None else make_detector()
    color = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    out = color.copy()
    obs = observe_tags(image, camera, layout, detector)
    for i, corners in detect_markers(image, detector):
        used = i in obs
        c = (obs[i].corners_px if used else corners).reshape(-1, 1, 2)
        pts = np.rint(c).astype(np.int32)
        cv2.polylines(out, [pts], True, (0, 200, 0) if used else (0, 0, 255), 1, cv2.LINE_AA)
        x, y = np.rint(c.reshape(-1, 2).min(axis=0)).astype(int)
        cv2.putText(out, str(i), (int(x), int(y) - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 200, 0) if used else (0, 0, 255), 1, cv2.LINE_AA)  # fmt: skip
    for i, o in obs.items():
        rvec = cv2.Rodrigues(o.R)[0]
        cv2.drawFrameAxes(out, camera.K, camera.dist, rvec, o.t_m, 0.5 * layout.size_of(i), 1)
    return out


#: The files of a QA report folder (besides ``overlay_*.png``).
REPORT_FILES = frozenset({"detections.csv", "coverage.png", "summary.json"})


def check_report_folder(folder: str | os.PathLike[str], overwrite: bool = False) -> None:
    """Raise ``ValueError`` unless ``folder`` is free, empty, or (with ``overwrite``) an
    earlier QA report: only its files, and a ``summary.json`` with the report's per-grasp
    table. Nothing else is ever written into or replaced."""
    out = Path(folder)
    if not (out.exists() or out.is_symlink()):
        return
    if not out.is_dir() or out.is_symlink():
        raise ValueError(f"--report {out}: exists and is not a folder")
    names = {p.name for p in out.iterdir()}
    if not names:
        return
    others = sorted(
        n for n in names - REPORT_FILES
        if not (n.startswith("overlay_") and n.endswith(".png"))
        and not (n.startswith(".") and n.endswith(".tmp"))
    )  # fmt: skip
    try:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        summary = None
    if others or not (isinstance(summary, dict) and "per_grasp" in summary):
        held = f" (it holds {', '.join(others[:3])})" if others else ""
        raise ValueError(
            f"--report {out}: not a label QA report{held}; refusing to write into it (nothing "
            "was changed: choose a new folder)"
        )
    if not overwrite:
        raise ValueError(
            f"--report {out}: holds an earlier report (pass --overwrite to replace it)"
        )


def write_label_report(
    folder: str | os.PathLike[str],
    report: LabelReport,
    layout: TagLayout,
    cameras: Sequence[Camera] = (),
    sources: Sequence[dict[str, Any]] = (),
    overlay_frames: Sequence[tuple[str, int]] = (),
) -> list[Path]:
    """Write the QA report of a labelling run (see the module docstring) into ``folder``.

    Args:
        report: from :func:`gripstate.groundtruth.label.label_dataset` (or a ``LabelError``).
        layout: the tag layout used.
        cameras, sources: the cameras and their frame sources, for the overlays.
        overlay_frames: ``(grasp id or SESSION, frame index)`` to draw, for every camera.
    Returns:
        the files written.
    """
    import cv2

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_detections_csv(report, out / "detections.csv")]
    files.append(plot_coverage(report, layout, out / "coverage.png"))
    summary = {
        **report.summary(),
        "frame_rate_hz": report.frame_rate_hz,
        "per_grasp": report.per_grasp,
    }
    files.append(out / "summary.json")
    atomic_write_text(files[-1], json.dumps(summary, indent=2, default=float) + "\n")
    det = make_detector()
    for cam, src in zip(cameras, sources, strict=False):
        for grasp, index in overlay_frames:
            if grasp not in src:
                continue
            for k, (_, img, _) in enumerate(src[grasp].frames()):
                if k == index:
                    if img is not None:
                        p = out / f"overlay_{cam.name}_{grasp}_{index:05d}.png".replace("<", "")
                        p = p.with_name(p.name.replace(">", ""))
                        cv2.imwrite(str(p), draw_overlay(img, cam, layout, det))
                        files.append(p)
                    break
    return files
