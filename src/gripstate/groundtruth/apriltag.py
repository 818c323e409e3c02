"""AprilTag detection and per-tag pose, and the tag layout of the rig.

Detection uses OpenCV's aruco module with the AprilTag 36h11 dictionary
(``cv2.aruco.ArucoDetector``, ``DICT_APRILTAG_36h11``). The pose of each tag comes from
``cv2.solvePnPGeneric`` with ``SOLVEPNP_IPPE_SQUARE`` on its four corners, given the tag size
(edge of the black square, metres). IPPE returns the two poses a planar square admits; both are
kept so that :func:`resolve_ambiguity` can pick, per tag, the one whose normal agrees with the
other tags (on this rig all tag normals are parallel).

Tag frame (OpenCV's marker convention): origin at the tag centre, x to the right of the printed
tag, y up (toward its top row), z = x cross y, out of the printed face toward the camera.

The :class:`TagLayout` says which tag id sits on which link: ``link`` 0 is the palm, link k
(1..J) is the phalanx driven by joint k of the finger (1 proximal, 2 medial, 3 distal on the
Robotiq). Each tag carries ``offset_deg``, the angle of its x axis from its link's reference
direction, measured about the tag's z axis; it is calibrated at a known pose (see
:func:`gripstate.groundtruth.angles.calibrate_offsets`). ``finger_sign`` (+1 or -1) says whether
closing that finger turns its links counter-clockwise (+1) or clockwise (-1) about the tags'
z axis. Layout files are JSON or TOML::

    {"format": "gripstate-tag-layout", "format_version": 1, "family": "tag36h11",
     "tag_size_m": 0.016, "finger_sign": {"A": -1, "B": 1, "C": 1},
     "tags": [{"id": 0, "link": "palm"},                       # shared by every finger
              {"id": 1, "finger": "A", "link": "1", "offset_deg": 0.0}, ...]}

A palm tag without ``finger`` serves every finger; one with ``finger`` serves only that finger.
A tag may override the size with ``size_m``, and sit on the link's other side face
(``"face": "back"``, for a camera on the other side of the hand).
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.dataset.io import atomic_write_text
from gripstate.groundtruth.camera import Camera
from gripstate.hand import Hand

__all__ = [
    "FAMILY",
    "LayoutError",
    "TagSpec",
    "TagLayout",
    "default_layout",
    "layout_from_tags",
    "load_layout",
    "save_layout",
    "TagObservation",
    "make_detector",
    "detect_markers",
    "tag_pose",
    "observe_tags",
    "resolve_ambiguity",
    "refine_corners",
    "tag_image",
]

FAMILY = "tag36h11"
LAYOUT_FORMAT = "gripstate-tag-layout"
LAYOUT_FORMAT_VERSION = 1
PALM = 0  # link index of the palm
FACES = ("front", "back")
N_TAGS_36H11 = 587
N_PROFILES = 24  # edge profiles per tag side in refine_corners


class LayoutError(ValueError):
    """A tag layout is inconsistent; the message names the file and field."""


# ---- layout -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class TagSpec:
    """One tag on the rig.

    Attributes:
        id: AprilTag 36h11 id (0..586).
        finger: finger name, or None for a palm tag shared by every finger.
        link: 0 = palm, k = the link driven by joint k of ``finger``.
        offset_deg: angle of the tag's x axis from the link's reference direction, degrees,
            about the tag's z axis (positive = counter-clockwise seen from the front of the tag).
        size_m: black-square edge, metres, or None for the layout's ``tag_size_m``.
        face: "front" (the default: the side the layout's ``finger_sign`` refers to) or
            "back" (glued on the opposite side face, for a camera on the other side of the
            hand; its z axis points the other way and is turned back by half a turn about x).
    """

    id: int
    finger: str | None
    link: int
    offset_deg: float = 0.0
    size_m: float | None = None
    face: str = "front"


@dataclass
class TagLayout:
    """Which tag is where. Validated against ``hand`` on creation.

    Attributes:
        hand: the hand whose fingers and joints the tags refer to.
        tags: every tag of the rig.
        tag_size_m: default black-square edge, metres.
        finger_sign: finger -> +1/-1, the sense of closing about the tags' z axis.
        family: AprilTag family; only "tag36h11" is supported.
        calibration: how the offsets were calibrated (known pose, frames used); free form.
    """

    hand: Hand
    tags: tuple[TagSpec, ...]
    tag_size_m: float = 0.016
    finger_sign: dict[str, int] = field(default_factory=dict)
    family: str = FAMILY
    calibration: dict[str, Any] = field(default_factory=dict)
    source: str = "tag layout"

    def __post_init__(self) -> None:
        src = self.source
        if self.family != FAMILY:
            raise LayoutError(f"{src}: field 'family' is {self.family!r}; only {FAMILY!r} works")
        if not (isinstance(self.tag_size_m, int | float) and 0 < self.tag_size_m < 1):
            raise LayoutError(f"{src}: field 'tag_size_m' must be in (0, 1) metres")
        self.tags = tuple(self.tags)
        ids = [t.id for t in self.tags]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise LayoutError(f"{src}: field 'tags': ids {dup} appear more than once")
        for t in self.tags:
            where = f"{src}: tag {t.id}"
            if not 0 <= t.id < N_TAGS_36H11:
                raise LayoutError(f"{where}: id must be in 0..{N_TAGS_36H11 - 1} for {FAMILY}")
            if t.finger is not None and t.finger not in self.hand.finger_names:
                raise LayoutError(
                    f"{where}: field 'finger' is {t.finger!r}; expected one of "
                    f"{list(self.hand.finger_names)} (or none for a shared palm tag)"
                )
            if t.finger is None and t.link != PALM:
                raise LayoutError(f"{where}: a tag without 'finger' must be on the palm")
            if t.finger is not None:
                n = self.hand.finger(t.finger).n_joints
                if not 0 <= t.link <= n:
                    raise LayoutError(f"{where}: field 'link' must be 'palm' or 1..{n}")
            if not math.isfinite(t.offset_deg):
                raise LayoutError(f"{where}: field 'offset_deg' must be finite")
            if t.size_m is not None and not 0 < t.size_m < 1:
                raise LayoutError(f"{where}: field 'size_m' must be in (0, 1) metres")
            if t.face not in FACES:
                raise LayoutError(f"{where}: field 'face' is {t.face!r}; expected one of {FACES}")
        for f in self.hand.finger_names:
            self.finger_sign.setdefault(f, 1)
        for f, s in self.finger_sign.items():
            if f not in self.hand.finger_names:
                raise LayoutError(f"{src}: field 'finger_sign' names unknown finger {f!r}")
            if s not in (1, -1):
                raise LayoutError(f"{src}: field 'finger_sign.{f}' must be 1 or -1, got {s!r}")

    @property
    def is_calibrated(self) -> bool:
        """True once the offsets come from a calibration (``tags calibrate`` fills
        ``calibration``); a layout straight from ``tags init`` has none."""
        return bool(self.calibration)

    def require_calibrated(self) -> None:
        """Raise :class:`LayoutError` for a layout whose offsets were never calibrated."""
        if not self.is_calibrated:
            raise LayoutError(
                f"{self.source}: the tag offsets are not calibrated (field 'calibration' is "
                "empty, as written by 'tags init'); run 'gripstate tags calibrate' with frames "
                "of the hand at a known pose, or, for offsets measured another way, describe "
                'how in \'calibration\' (e.g. {"method": "protractor"})'
            )

    # ---- look-ups ---------------------------------------------------------------------------
    def by_id(self) -> dict[int, TagSpec]:
        return {t.id: t for t in self.tags}

    def size_of(self, tag_id: int) -> float:
        spec = self.by_id()[tag_id]
        return spec.size_m if spec.size_m is not None else self.tag_size_m

    def link_tags(self, finger: str, link: int) -> list[TagSpec]:
        """Tags that measure ``link`` of ``finger`` (palm: shared palm tags and its own)."""
        if link == PALM:
            return [t for t in self.tags if t.link == PALM and t.finger in (None, finger)]
        return [t for t in self.tags if t.finger == finger and t.link == link]

    def missing_links(self) -> list[str]:
        """Links that no tag measures, as "A1", "Bpalm"... (their joints are never labelled)."""
        out = []
        for f in self.hand.fingers:
            for k in range(f.n_joints + 1):
                if not self.link_tags(f.name, k):
                    out.append(f"{f.name}{'palm' if k == PALM else f.joints[k - 1].name}")
        return out

    def with_offsets(self, offsets_deg: dict[int, float], calibration: dict[str, Any]) -> TagLayout:
        tags = tuple(
            replace(t, offset_deg=float(offsets_deg.get(t.id, t.offset_deg))) for t in self.tags
        )
        return replace(self, tags=tags, calibration=calibration)

    # ---- (de)serialisation --------------------------------------------------------------------
    def _link_name(self, t: TagSpec) -> str:
        if t.link == PALM:
            return "palm"
        assert t.finger is not None
        return self.hand.finger(t.finger).joints[t.link - 1].name

    def to_dict(self) -> dict[str, Any]:
        tags = []
        for t in self.tags:
            d: dict[str, Any] = {"id": t.id, "link": self._link_name(t)}
            if t.finger is not None:
                d["finger"] = t.finger
            d["offset_deg"] = t.offset_deg
            if t.size_m is not None:
                d["size_m"] = t.size_m
            if t.face != "front":
                d["face"] = t.face
            tags.append(d)
        return {
            "format": LAYOUT_FORMAT,
            "format_version": LAYOUT_FORMAT_VERSION,
            "family": self.family,
            "hand": self.hand.name,
            "tag_size_m": self.tag_size_m,
            "finger_sign": dict(self.finger_sign),
            "tags": tags,
            "calibration": self.calibration,
        }

    @classmethod
    def from_dict(cls, d: Any, hand: Hand, source: str = "tag layout") -> TagLayout:
        """Parse a layout (JSON or TOML content); errors name ``source`` and the field."""
        if not isinstance(d, dict):
            raise LayoutError(f"{source}: expected an object/table at the top level")
        if d.get("format", LAYOUT_FORMAT) != LAYOUT_FORMAT:
            raise LayoutError(
                f"{source}: field 'format' is {d['format']!r}, expected {LAYOUT_FORMAT!r}"
            )
        if d.get("format_version", LAYOUT_FORMAT_VERSION) != LAYOUT_FORMAT_VERSION:
            raise LayoutError(f"{source}: field 'format_version' must be {LAYOUT_FORMAT_VERSION}")
        if d.get("hand", hand.name) != hand.name:
            raise LayoutError(f"{source}: field 'hand' is {d['hand']!r}, expected {hand.name!r}")
        raw = d.get("tags")
        if not isinstance(raw, list) or not raw:
            raise LayoutError(f"{source}: field 'tags' must be a non-empty list")
        tags = []
        for i, t in enumerate(raw):
            where = f"{source}: field 'tags[{i}]'"
            if not isinstance(t, dict):
                raise LayoutError(f"{where}: expected an object with 'id' and 'link'")
            for key in ("id", "link"):
                if key not in t:
                    raise LayoutError(f"{where}: missing field {key!r}")
            unknown = set(t) - {"id", "finger", "link", "offset_deg", "size_m", "face"}
            if unknown:
                raise LayoutError(f"{where}: unknown field(s) {sorted(unknown)}")
            if not isinstance(t["id"], int) or isinstance(t["id"], bool):
                raise LayoutError(f"{where}: field 'id' must be an integer, got {t['id']!r}")
            finger = t.get("finger")
            finger = None if finger in (None, "") else str(finger)
            link = _parse_link(t["link"], finger, hand, where)
            try:
                offset = float(t.get("offset_deg", 0.0))
                size = None if t.get("size_m") is None else float(t["size_m"])
            except (TypeError, ValueError):
                raise LayoutError(f"{where}: 'offset_deg' and 'size_m' must be numbers") from None
            tags.append(TagSpec(t["id"], finger, link, offset, size, str(t.get("face", "front"))))
        sign = d.get("finger_sign", {}) or {}
        if not isinstance(sign, dict):
            raise LayoutError(f"{source}: field 'finger_sign' must map finger -> 1 or -1")
        try:
            size_m = float(d.get("tag_size_m", 0.016))
        except (TypeError, ValueError):
            raise LayoutError(f"{source}: field 'tag_size_m' must be a number (metres)") from None
        return cls(
            hand=hand,
            tags=tuple(tags),
            tag_size_m=size_m,
            finger_sign={str(k): v for k, v in sign.items()},
            family=str(d.get("family", FAMILY)),
            calibration=d.get("calibration") or {},
            source=source,
        )


def _parse_link(value: Any, finger: str | None, hand: Hand, where: str) -> int:
    name = str(value).strip()
    if name.lower() == "palm":
        return PALM
    if finger is None:
        raise LayoutError(f"{where}: link {name!r} needs a 'finger'")
    if finger not in hand.finger_names:
        raise LayoutError(
            f"{where}: field 'finger' is {finger!r}; expected one of {list(hand.finger_names)}"
        )
    names = [j.name for j in hand.finger(finger).joints]
    if name not in names:
        raise LayoutError(f"{where}: field 'link' is {name!r}; expected 'palm' or one of {names}")
    return names.index(name) + 1


def default_layout(hand: Hand, tag_size_m: float = 0.016) -> TagLayout:
    """One shared palm tag (id 0), then one tag per link, finger by finger, from the palm out.

    Robotiq: id 0 palm; A1, A2, A3 = ids 1, 2, 3; B = 4, 5, 6; C = 7, 8, 9. Offsets are zero
    until calibrated. ``finger_sign`` assumes the tags face a camera on the palm's -y side, with
    z out of the palm: a finger closing toward +x then turns clockwise in the image (-1).
    Check it at calibration (closing a finger must increase its angles).
    """
    tags = [TagSpec(0, None, PALM)]
    next_id = 1
    for f in hand.fingers:
        for k in range(1, f.n_joints + 1):
            tags.append(TagSpec(next_id, f.name, k))
            next_id += 1
    sign = {f.name: (-1 if f.closing_direction[0] > 0 else 1) for f in hand.fingers}
    return TagLayout(hand, tuple(tags), tag_size_m, sign, source="default layout")


def layout_from_tags(
    hand: Hand, tags: list[dict[str, Any]], tag_size_m: float = 0.016, source: str = "tag list"
) -> TagLayout:
    """A layout from plain records ``{"id", "finger" (None = palm), "link" (0 = palm),
    "face"}`` (e.g. the simulated rig's ``gripstate.sim.tagged.tag_ids``), with the default
    ``finger_sign`` and zero offsets (uncalibrated)."""
    specs = tuple(
        TagSpec(int(t["id"]), t.get("finger"), int(t["link"]), face=str(t.get("face", "front")))
        for t in tags
    )
    sign = default_layout(hand).finger_sign
    return TagLayout(hand, specs, tag_size_m, dict(sign), source=source)


def load_layout(path: str | os.PathLike[str], hand: Hand) -> TagLayout:
    """Read a tag layout from JSON (``.json``) or TOML (``.toml``)."""
    path = Path(path)
    if not path.is_file():
        raise LayoutError(f"{path}: no such tag layout file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise LayoutError(
            f"{path}: not a text file (byte {e.start} is not UTF-8); expected a JSON or TOML "
            "tag layout"
        ) from None
    try:
        if path.suffix.lower() == ".toml":
            d = tomllib.loads(text)
        else:
            d = json.loads(text)
    except json.JSONDecodeError as e:
        raise LayoutError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except tomllib.TOMLDecodeError as e:
        raise LayoutError(f"{path}: not valid TOML ({e})") from None
    return TagLayout.from_dict(d, hand, source=str(path))


def save_layout(
    layout: TagLayout,
    path: str | os.PathLike[str],
    overwrite: bool = False,
    replace_calibrated: bool = True,
) -> Path:
    """Write ``layout`` as JSON atomically; ``overwrite`` replaces only a tag layout file, and
    without ``replace_calibrated`` only an uncalibrated one (``tags init`` must not reset the
    offsets ``tags calibrate`` measured)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise LayoutError(f"{path}: already exists (pass --overwrite to replace it)")
    if path.exists():
        try:
            old = load_layout(path, layout.hand)
        except LayoutError as e:
            raise LayoutError(
                f"{path}: exists and is not a tag layout ({e}); refusing to replace it (nothing "
                "was changed)"
            ) from None
        if not replace_calibrated and old.calibration:
            raise LayoutError(
                f"{path}: a calibrated tag layout (its offsets were measured by tags "
                "calibrate); refusing to replace it with an uncalibrated one (nothing was "
                "changed: choose another --out)"
            )
    atomic_write_text(path, json.dumps(layout.to_dict(), indent=2) + "\n")
    return path


# ---- detection and pose ----------------------------------------------------------------------
@dataclass
class TagObservation:
    """One tag seen in one image.

    Attributes:
        id: tag id.
        corners_px: (4, 2) corners in pixels, OpenCV order (top-left, top-right, bottom-right,
            bottom-left of the printed tag).
        R: (3, 3) rotation tag -> camera of the chosen pose.
        t_m: (3,) tag centre in the camera frame, metres.
        error_px: RMS reprojection error of the chosen pose, pixels.
        area_px: area of the tag's image quadrilateral, square pixels.
        alternatives: the other IPPE pose(s) as (R, t_m, error_px).
    """

    id: int
    corners_px: np.ndarray
    R: np.ndarray
    t_m: np.ndarray
    error_px: float
    area_px: float
    alternatives: list[tuple[np.ndarray, np.ndarray, float]] = field(default_factory=list)

    @property
    def weight(self) -> float:
        """Fusion weight: tag area over (1 + (error / 0.5 px)^2).

        The rotation noise of a square tag scales as corner noise / apparent edge, so its
        variance as 1 / area; a large reprojection error flags a bad fit (blur, partial
        occlusion) and down-weights it.
        """
        return float(self.area_px / (1.0 + (self.error_px / 0.5) ** 2))


def make_detector() -> Any:
    """A ``cv2.aruco.ArucoDetector`` for AprilTag 36h11 with sub-pixel corner refinement."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 3
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    return cv2.aruco.ArucoDetector(dictionary, params)


def detect_markers(image: np.ndarray, detector: Any = None) -> list[tuple[int, np.ndarray]]:
    """AprilTag 36h11 markers in ``image`` (H, W) or (H, W, 3) uint8, as (id, corners (4, 2))."""
    import cv2

    detector = detector if detector is not None else make_detector()
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return []
    return [
        (int(i), c.reshape(4, 2).astype(np.float64))
        for i, c in zip(ids.ravel(), corners, strict=True)
    ]


def refine_corners(
    gray: np.ndarray, corners_px: np.ndarray, iterations: int = 3
) -> np.ndarray | None:
    """Sub-pixel corners of a tag from straight-line fits to its outer black edges.

    OpenCV's corner refinements lock onto the tag's inner bit corners at small sizes (errors
    of about 1 px at 30 px tags, enough for 2 deg of rotation error). Instead, along each side
    of the detected quad this samples ``N_PROFILES`` intensity profiles across the edge
    (between 15 % and 85 % of the side, half a bit deep on each side: black border inside,
    white quiet zone outside), takes the gradient-weighted centroid of each profile as the edge
    point, fits a line to the points (total least squares, outliers dropped) and intersects
    neighbouring lines. Lens distortion bends a tag's edges negligibly over its few dozen
    pixels; the corners stay in the (distorted) image and ``solvePnP`` gets the distortion.

    The fit is repeated ``iterations`` times, each from the previous corners (the detector's
    corners can be off by more than the profile depth).

    Args:
        gray: (H, W) uint8 image.
        corners_px: (4, 2) detected corners, OpenCV order.
    Returns:
        (4, 2) refined corners, or None if an edge cannot be fitted.
    """
    start = c = np.asarray(corners_px, np.float64)
    bit = float(np.linalg.norm(np.roll(start, -1, axis=0) - start, axis=1).mean()) / 8.0
    pad = int(np.ceil(max(3.0, bit))) + 4
    x0, y0 = np.maximum(np.floor(start.min(axis=0)).astype(int) - pad, 0)
    x1, y1 = np.ceil(start.max(axis=0)).astype(int) + pad
    roi = np.asarray(gray[y0:y1, x0:x1], np.float32)  # float once: sub-pixel profiles
    c = start - [x0, y0]
    for _ in range(iterations):
        c = _refine_once(roi, c)
        if c is None:
            return None
    c = c + [x0, y0]
    if np.max(np.linalg.norm(c - start, axis=1)) > max(3.0, bit):
        return None  # the fit wandered off: not a clean tag edge
    return c


def _refine_once(gray: np.ndarray, c: np.ndarray) -> np.ndarray | None:
    """One line fit of the four sides; ``gray`` (h, w) float32, ``c`` (4, 2) in its pixels."""
    import cv2

    a, b = c, np.roll(c, -1, axis=0)  # side i runs from corner i to corner i + 1
    length = np.linalg.norm(b - a, axis=1, keepdims=True)  # (4, 1)
    depth = max(0.5 * float(length.mean()) / 8.0, 1.0)  # half a bit, px
    s = np.linspace(0.15, 0.85, N_PROFILES)
    r = np.linspace(-depth, depth, max(int(2 * depth / 0.2) | 1, 9))
    d = (b - a) / length
    n = np.stack([d[:, 1], -d[:, 0]], axis=1)
    outward = np.sign(np.sum(n * ((a + b) / 2 - c.mean(axis=0)), axis=1, keepdims=True))
    n = n * outward  # dark inside (r < 0), bright outside (r > 0)
    base = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]  # (4, P, 2)
    pts = base[:, :, None, :] + r[None, None, :, None] * n[:, None, None, :]  # (4, P, R, 2)
    prof = cv2.remap(
        gray,
        pts[..., 0].reshape(4 * N_PROFILES, -1).astype(np.float32),
        pts[..., 1].reshape(4 * N_PROFILES, -1).astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).reshape(4, N_PROFILES, -1)  # (4, P, R)
    grad = np.clip(np.diff(prof, axis=2), 0, None)  # dark -> bright along +n
    wsum = grad.sum(axis=2)  # (4, P)
    w = (wsum > 1e-3 * (np.ptp(prof, axis=2) + 1)).astype(np.float64)
    off = (grad * (0.5 * (r[1:] + r[:-1]))).sum(axis=2) / np.maximum(wsum, 1e-9)
    edge = base + off[..., None] * n[:, None, :]  # (4, P, 2) edge points
    for _ in range(2):  # total least squares per side, then drop outliers and refit
        if np.any(w.sum(axis=1) < 4):
            return None
        m = (w[..., None] * edge).sum(axis=1) / w.sum(axis=1)[:, None]  # (4, 2)
        e = edge - m[:, None, :]
        cov = np.einsum("sp,spi,spj->sij", w, e, e)
        _, vecs = np.linalg.eigh(cov)  # ascending: vecs[..., 1] = line direction
        normal = vecs[..., 0]
        res = np.abs(np.einsum("spi,si->sp", e, normal))
        srt = np.sort(np.where(w > 0, res, np.inf), axis=1)  # median of the kept residuals
        mad = srt[np.arange(4), (np.count_nonzero(w, axis=1) - 1) // 2] + 1e-3
        w = w * (res < 4 * 1.4826 * mad[:, None])
    direction = vecs[..., 1]
    out = np.empty((4, 2))
    for i in range(4):  # corner i: end of side i - 1, start of side i
        A = np.stack([direction[i - 1], -direction[i]], axis=1)
        if abs(np.linalg.det(A)) < 1e-6:
            return None
        u = np.linalg.solve(A, m[i] - m[i - 1])
        out[i] = m[i - 1] + u[0] * direction[i - 1]
    return out


def _square(size_m: float) -> np.ndarray:
    h = size_m / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)


def tag_pose(
    corners_px: np.ndarray, size_m: float, camera: Camera, tag_id: int = -1
) -> TagObservation | None:
    """Pose of one square tag from its (4, 2) corners with ``SOLVEPNP_IPPE_SQUARE``.

    Returns the lower-error solution first and the other in ``alternatives``; None if OpenCV
    finds no solution.
    """
    import cv2

    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
        _square(size_m),
        corners_px.reshape(4, 1, 2).astype(np.float64),
        camera.K,
        camera.dist,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    if not n:
        return None
    sols = sorted(
        (
            (cv2.Rodrigues(r)[0], np.asarray(t, np.float64).reshape(3), float(e))
            for r, t, e in zip(rvecs, tvecs, np.asarray(errs).ravel(), strict=True)
        ),
        key=lambda s: s[2],
    )
    x, y = corners_px[:, 0], corners_px[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    R, t, e = sols[0]
    return TagObservation(tag_id, corners_px, R, t, e, area, alternatives=sols[1:])


def observe_tags(
    image: np.ndarray,
    camera: Camera,
    layout: TagLayout,
    detector: Any = None,
    source: str = "",
    refine: bool = True,
    diagnostics: dict[str, list[int]] | None = None,
) -> dict[int, TagObservation]:
    """Detect the layout's tags in one image and solve each pose (tag -> camera).

    Corners are refined with :func:`refine_corners` (a tag whose edges do not fit is dropped).
    Ids not in the layout are ignored; an id seen twice in one image is dropped (it cannot be
    told apart). The image size must match the calibration.

    ``diagnostics``, when given, is filled with what was found and why tags were dropped, as
    lists of ids: ``detected`` (every 36h11 marker), ``foreign`` (not in the layout),
    ``duplicate`` (seen twice), ``edge_fit_failed`` (edges did not fit: blur, partial cover),
    ``no_pose`` (no PnP solution).
    """
    import cv2

    camera.check_image(image.shape, source or "image")
    found = detect_markers(image, detector)
    specs = layout.by_id()
    counts: dict[int, int] = {}
    for i, _ in found:
        counts[i] = counts.get(i, 0) + 1
    out = {}
    diag: dict[str, list[int]] = {
        "detected": sorted(counts),
        "foreign": sorted(i for i in counts if i not in specs),
        "duplicate": sorted(i for i, n in counts.items() if n > 1 and i in specs),
        "edge_fit_failed": [],
        "no_pose": [],
    }
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    for i, corners in found:
        if i not in specs or counts[i] > 1:
            continue
        if refine:
            refined = refine_corners(gray, corners)
            if refined is None:
                diag["edge_fit_failed"].append(i)
                continue  # no clean straight edges: partly covered or blurred, not trusted
            corners = refined
        obs = tag_pose(corners, layout.size_of(i), camera, i)
        if obs is not None:
            out[i] = obs
        else:
            diag["no_pose"].append(i)
    if diagnostics is not None:
        diagnostics.update(diag)
    return out


def resolve_ambiguity(
    observations: dict[int, TagObservation], max_error_ratio: float = 4.0, floor_px: float = 0.5
) -> dict[int, TagObservation]:
    """Pick, for each tag, the IPPE solution whose z axis agrees with the others'.

    All tags of the rig have parallel z axes. The consensus normal is the weighted mean z of the
    best solutions; a tag switches to its alternative when the alternative's z is closer to
    the consensus and its error is below ``max_error_ratio * max(error, floor_px)``.
    Observations are in one camera's frame. Returns new observations; the input is untouched.
    """
    if len(observations) < 2:
        return dict(observations)
    z = sum(o.weight * o.R[:, 2] for o in observations.values())
    norm = float(np.linalg.norm(z))
    if norm == 0:
        return dict(observations)
    z = z / norm
    out = {}
    for i, o in observations.items():
        best = o
        for R, t, e in o.alternatives:
            if float(R[:, 2] @ z) > float(o.R[:, 2] @ z) and e < max_error_ratio * max(
                o.error_px, floor_px
            ):
                best = TagObservation(
                    i, o.corners_px, R, t, e, o.area_px, [(o.R, o.t_m, o.error_px)]
                )
        out[i] = best
    return out


def tag_image(tag_id: int, px_per_bit: int = 10, margin_bits: int = 1) -> np.ndarray:
    """Printable 36h11 tag: (n, n) uint8, black square of 8 bits edge plus a white margin.

    The black square spans ``8 * px_per_bit`` pixels (that edge is the layout's tag size); the
    white quiet zone around it is ``margin_bits`` bits wide.
    """
    import cv2

    if not 0 <= tag_id < N_TAGS_36H11:
        raise LayoutError(f"tag id {tag_id}: must be in 0..{N_TAGS_36H11 - 1} for {FAMILY}")
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, 8 * px_per_bit)
    m = margin_bits * px_per_bit
    return cv2.copyMakeBorder(marker, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
