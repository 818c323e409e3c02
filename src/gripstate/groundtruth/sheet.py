"""A printable sheet of the rig's tags, drawn as vectors with exact millimetre geometry.

:func:`tag_sheet` lays the layout's tags out on a page (A4 by default) as filled squares, one per
black bit of each 36h11 code (``cv2.aruco``), so a printer reproduces them at their physical
size at any resolution: the black square of a 16 mm tag is 16 mm, not a whole number of printer
dots. Around each tag: its quiet zone (1 bit), cut marks at the plate corners, the id and the
link it goes on below. A 50 mm scale bar with 10 mm ticks and a line saying what to measure sit
at the top. Save the figure as PDF (``save_tag_sheet``) and print at 100 % ("actual size").
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.groundtruth.apriltag import N_TAGS_36H11, LayoutError, TagLayout

__all__ = ["PAGE_SIZES_MM", "tag_bits", "tag_sheet", "save_tag_sheet"]

PAGE_SIZES_MM = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
MM_PER_INCH = 25.4
MARGIN_MM = 12.0  # page margin
GAP_MM = 8.0  # between plates (cut marks and labels live there)
CUT_MM = 2.5  # length of a cut mark
SCALE_BAR_MM = 50.0


def tag_bits(tag_id: int) -> np.ndarray:
    """(8, 8) bool, True = black, of a 36h11 tag including its black border (cv2.aruco)."""
    import cv2

    if not 0 <= tag_id < N_TAGS_36H11:
        raise LayoutError(f"tag id {tag_id}: must be in 0..{N_TAGS_36H11 - 1} for tag36h11")
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    return cv2.aruco.generateImageMarker(d, tag_id, 8) < 128


def _where(layout: TagLayout, tag_id: int) -> str:
    t = layout.by_id()[tag_id]
    if t.finger is None:
        return "palm"
    if t.link == 0:
        return f"palm ({t.finger})"
    return f"{t.finger}{layout.hand.finger(t.finger).joints[t.link - 1].name}"


def tag_sheet(layout: TagLayout, page: str = "a4") -> Any:
    """A matplotlib figure of the page, one data unit = 1 mm, origin at the bottom left.

    Raises:
        LayoutError: the tags do not fit on one page.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    if page not in PAGE_SIZES_MM:
        raise ValueError(f"page {page!r}: expected one of {sorted(PAGE_SIZES_MM)}")
    W, H = PAGE_SIZES_MM[page]
    fig = Figure(figsize=(W / MM_PER_INCH, H / MM_PER_INCH))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, W)
    ax.set_ylim(0, H)
    ax.set_axis_off()
    # header: scale bar and instructions
    top = H - MARGIN_MM
    ax.add_patch(Rectangle((MARGIN_MM, top - 2), SCALE_BAR_MM, 2, color="k", lw=0))
    for k in range(int(SCALE_BAR_MM // 10) + 1):
        ax.plot([MARGIN_MM + 10 * k] * 2, [top - 2, top - 4], color="k", lw=0.3)
        ax.text(MARGIN_MM + 10 * k, top - 6.5, f"{10 * k}", ha="center", fontsize=5)
    sizes = sorted({layout.size_of(t.id) for t in layout.tags})
    ax.text(
        MARGIN_MM + SCALE_BAR_MM + 6, top - 1,
        f"AprilTag 36h11, {layout.hand.name}. Print at 100 % (actual size, no fit to page). "
        "The bar is 50 mm;\nthe black square of each tag must measure "
        + ", ".join(f"{1000 * s:.2f} mm" for s in sizes)
        + ". Cut along the marks (1-bit white border kept).",
        va="top", fontsize=5.5,
    )  # fmt: skip
    # plates, row by row
    x, y_top, row_h = MARGIN_MM, top - 14.0, 0.0
    for t in layout.tags:
        size_mm = 1000 * layout.size_of(t.id)
        bit = size_mm / 8
        plate = size_mm + 2 * bit
        if x + plate > W - MARGIN_MM:
            x, y_top, row_h = MARGIN_MM, y_top - row_h - GAP_MM, 0.0
        if y_top - plate < MARGIN_MM:
            raise LayoutError(f"{layout.source}: the tags do not fit on one {page} page")
        x0, y0 = x + bit, y_top - bit - size_mm  # bottom-left of the black square
        bits = tag_bits(t.id)
        for r, c in zip(*np.nonzero(bits), strict=True):
            ax.add_patch(
                Rectangle((x0 + c * bit, y0 + (7 - r) * bit), bit, bit, color="k", lw=0,
                          antialiased=False)
            )  # fmt: skip
        px0, py0, px1, py1 = x, y_top - plate, x + plate, y_top
        for cx, cy, sx, sy in ((px0, py0, -1, -1), (px1, py0, 1, -1), (px0, py1, -1, 1),
                               (px1, py1, 1, 1)):  # fmt: skip
            ax.plot([cx, cx + sx * CUT_MM], [cy, cy], color="k", lw=0.2)
            ax.plot([cx, cx], [cy, cy + sy * CUT_MM], color="k", lw=0.2)
        ax.text(
            (px0 + px1) / 2, py0 - 1.2, f"id {t.id}  {_where(layout, t.id)}  {size_mm:g} mm",
            ha="center", va="top", fontsize=4.5,
        )  # fmt: skip
        x += plate + GAP_MM
        row_h = max(row_h, plate + 3.0)
    return fig


def save_tag_sheet(
    layout: TagLayout, path: str | os.PathLike[str], page: str = "a4", overwrite: bool = False
) -> Path:
    """Write :func:`tag_sheet` as a PDF (vector, exact size), atomically."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise LayoutError(f"{path}: already exists (pass --overwrite to replace it)")
    if path.exists() and not is_tag_sheet(path):
        raise LayoutError(
            f"{path}: exists and is not a tag sheet gripstate wrote; refusing to replace it "
            "(nothing was changed: choose another --out)"
        )
    fig = tag_sheet(layout, page)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.pdf")
    try:
        fig.savefig(
            tmp,
            format="pdf",
            metadata={"Title": f"{layout.hand.name} AprilTag sheet", "Creator": SHEET_CREATOR},
        )
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


#: The PDF ``Creator`` of a tag sheet: how an earlier sheet is known before it is replaced.
SHEET_CREATOR = "gripstate tags render"


def is_tag_sheet(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a PDF that :func:`save_tag_sheet` wrote (its Creator entry)."""
    try:
        with open(path, "rb") as f:
            data = f.read(1 << 22)
    except OSError:
        return False
    return data.startswith(b"%PDF") and f"({SHEET_CREATOR})".encode() in data
