"""Camera calibration as data: intrinsics, distortion, image size and extrinsics in one JSON file.

A :class:`Camera` is what the ground-truth stage needs to turn tag corners (pixels) into tag
poses (metres, radians): the pinhole matrix ``K`` (3, 3) in pixels, OpenCV distortion
coefficients ``(k1, k2, p1, p2[, k3[, ...]])``, the image size the calibration holds for, and
optionally the camera's pose in a world frame shared by all cameras of the rig.

File format (``camera.json``)::

    {
      "format": "gripstate-camera", "format_version": 1,
      "name": "cam1",
      "image_size": [1280, 720],                      # width, height in pixels
      "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],     # pixels
      "dist": [k1, k2, p1, p2, k3],                   # OpenCV order, dimensionless
      "extrinsics": {"R_world_camera": [[...], [...], [...]],   # or null
                     "t_world_camera_m": [x, y, z]},
      "rms_reprojection_px": 0.21,                    # or null
      "provenance": {...}
    }

``R_world_camera`` maps camera-frame vectors to the world frame (``x_w = R x_c + t``). Joint
angles only need rotations, so a rig without extrinsics still works: with two cameras the
relative rotation is then estimated from tags both cameras see (see ``angles.py``).

:func:`calibrate_from_images` runs ``cv2.calibrateCamera`` on a folder or a video of chessboard
or ChArUco images and returns a :class:`Camera`; :func:`save_camera` writes it atomically.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gripstate.dataset.io import atomic_write_text

__all__ = [
    "CAMERA_FORMAT",
    "Camera",
    "CalibrationError",
    "BoardSpec",
    "load_camera",
    "save_camera",
    "calibrate_from_images",
    "board_object_points",
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "read_images",
]

CAMERA_FORMAT = "gripstate-camera"
CAMERA_FORMAT_VERSION = 1
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm")


class CalibrationError(ValueError):
    """A calibration file or calibration run is unusable; the message names file and field."""


def _matrix(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: expected numbers of shape {shape}") from None
    if a.shape != shape:
        raise CalibrationError(f"{where}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{where}: values must be finite")
    return a


@dataclass
class Camera:
    """A calibrated pinhole camera with OpenCV distortion.

    Attributes:
        K: (3, 3) intrinsic matrix, pixels; ``K[2] == [0, 0, 1]``, positive focal lengths.
        dist: (n,) distortion coefficients in OpenCV order, n in {4, 5, 8, 12, 14}.
        image_size: (width, height) in pixels the calibration holds for.
        R_world_camera: (3, 3) rotation camera -> world, or None when not calibrated.
        t_world_camera_m: (3,) camera position in the world frame, metres, or None.
        name: label used in messages and provenance.
        rms_reprojection_px: RMS reprojection error of the calibration, pixels, if known.
        provenance: how the calibration was made (images, board, versions).
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    R_world_camera: np.ndarray | None = None
    t_world_camera_m: np.ndarray | None = None
    name: str = "camera"
    rms_reprojection_px: float | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"camera {self.name!r}"
        self.K = _matrix(self.K, (3, 3), f"{where}: field 'K'")
        if not (self.K[0, 0] > 0 and self.K[1, 1] > 0) or not np.allclose(self.K[2], [0, 0, 1]):
            raise CalibrationError(
                f"{where}: field 'K' must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
            )
        self.dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        if self.dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(self.dist)):
            raise CalibrationError(
                f"{where}: field 'dist' must hold 4, 5, 8, 12 or 14 finite OpenCV distortion "
                f"coefficients, got {self.dist.size}"
            )
        size = tuple(int(v) for v in self.image_size)
        if len(size) != 2 or min(size) <= 0:
            raise CalibrationError(f"{where}: field 'image_size' must be [width, height] > 0")
        self.image_size = (size[0], size[1])
        if (self.R_world_camera is None) != (self.t_world_camera_m is None):
            raise CalibrationError(f"{where}: extrinsics need both R_world_camera and t")
        if self.R_world_camera is not None:
            R = _matrix(self.R_world_camera, (3, 3), f"{where}: field 'extrinsics.R_world_camera'")
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
                raise CalibrationError(
                    f"{where}: field 'extrinsics.R_world_camera' is not a rotation matrix"
                )
            self.R_world_camera = R
            self.t_world_camera_m = _matrix(
                self.t_world_camera_m, (3,), f"{where}: field 'extrinsics.t_world_camera_m'"
            )

    @property
    def has_extrinsics(self) -> bool:
        return self.R_world_camera is not None

    def check_image(self, shape: tuple[int, ...], source: str) -> None:
        """Raise if an image of ``shape`` (H, W[, C]) does not match the calibrated size."""
        h, w = int(shape[0]), int(shape[1])
        if (w, h) != self.image_size:
            raise CalibrationError(
                f"{source}: image is {w}x{h} px but camera {self.name!r} was calibrated for "
                f"{self.image_size[0]}x{self.image_size[1]} px"
            )

    def to_dict(self) -> dict[str, Any]:
        extr = None
        if self.R_world_camera is not None and self.t_world_camera_m is not None:
            extr = {
                "R_world_camera": self.R_world_camera.tolist(),
                "t_world_camera_m": self.t_world_camera_m.tolist(),
            }
        return {
            "format": CAMERA_FORMAT,
            "format_version": CAMERA_FORMAT_VERSION,
            "name": self.name,
            "image_size": list(self.image_size),
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "extrinsics": extr,
            "rms_reprojection_px": self.rms_reprojection_px,
            "provenance": self.provenance,
        }

    @classmethod
    def from_dict(cls, d: Any, source: str = "camera") -> Camera:
        """Parse :meth:`to_dict` output; errors name ``source`` and the field."""
        if not isinstance(d, dict):
            raise CalibrationError(f"{source}: expected a JSON object at the top level")
        if d.get("format") != CAMERA_FORMAT:
            raise CalibrationError(
                f"{source}: field 'format' is {d.get('format')!r}, expected {CAMERA_FORMAT!r}"
            )
        if d.get("format_version") != CAMERA_FORMAT_VERSION:
            raise CalibrationError(
                f"{source}: field 'format_version' is {d.get('format_version')!r}, this "
                f"gripstate reads version {CAMERA_FORMAT_VERSION}"
            )
        for key in ("K", "dist", "image_size"):
            if key not in d:
                raise CalibrationError(f"{source}: missing field {key!r}")
        extr = d.get("extrinsics")
        R = t = None
        if extr is not None:
            if not isinstance(extr, dict) or "R_world_camera" not in extr:
                raise CalibrationError(
                    f"{source}: field 'extrinsics' must be null or an object with "
                    "'R_world_camera' and 't_world_camera_m'"
                )
            R, t = extr.get("R_world_camera"), extr.get("t_world_camera_m")
        rms = d.get("rms_reprojection_px")
        if rms is not None and not (isinstance(rms, int | float) and math.isfinite(rms)):
            raise CalibrationError(f"{source}: field 'rms_reprojection_px' must be a number")
        try:
            return cls(
                K=d["K"],
                dist=d["dist"],
                image_size=tuple(d["image_size"]),
                R_world_camera=R,
                t_world_camera_m=t,
                name=str(d.get("name", Path(source).stem)),
                rms_reprojection_px=rms,
                provenance=d.get("provenance") or {},
            )
        except CalibrationError as e:
            raise CalibrationError(f"{source}: {e}") from None
        except (TypeError, ValueError) as e:
            raise CalibrationError(f"{source}: malformed camera calibration ({e})") from None


def load_camera(path: str | os.PathLike[str]) -> Camera:
    """Read a camera calibration JSON file (see the module docstring for the format)."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such camera calibration file")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise CalibrationError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except UnicodeDecodeError as e:
        raise CalibrationError(
            f"{path}: not a text file (byte {e.start} is not UTF-8); expected a camera "
            "calibration JSON"
        ) from None
    return Camera.from_dict(d, source=str(path))


#: ``provenance.tool`` of a calibration made from board images (``gripstate calibrate``).
CALIBRATE_TOOL = "gripstate.groundtruth.camera.calibrate_from_images"


def save_camera(
    camera: Camera,
    path: str | os.PathLike[str],
    overwrite: bool = False,
    replaces_tool: str | None = None,
) -> Path:
    """Write ``camera`` as JSON atomically; refuses to replace a file unless ``overwrite``, and
    even then replaces only a camera calibration (anything else there is left as it is) and,
    with ``replaces_tool``, only one whose ``provenance.tool`` is that (the same command's)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise CalibrationError(f"{path}: already exists (pass --overwrite to replace it)")
    if path.exists():
        try:
            old = load_camera(path)
        except CalibrationError as e:
            raise CalibrationError(
                f"{path}: exists and is not a camera calibration ({e}); refusing to replace it "
                "(nothing was changed)"
            ) from None
        prov = old.provenance if isinstance(old.provenance, dict) else {}
        made_by = prov.get("tool") or prov.get("source") or "unknown"
        if replaces_tool is not None and made_by != replaces_tool:
            raise CalibrationError(
                f"{path}: a camera calibration made by {made_by!r}, not by this command; "
                "refusing to replace it (nothing was changed: choose another --out)"
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(camera.to_dict(), indent=2) + "\n")
    return path


# ---- calibration from images ----------------------------------------------------------------
@dataclass(frozen=True)
class BoardSpec:
    """A calibration target.

    Attributes:
        kind: "chessboard" or "charuco".
        cols, rows: squares along x and y (a chessboard of cols x rows squares has
            (cols - 1) x (rows - 1) inner corners).
        square_m: edge of one square, metres.
        marker_m: ChArUco marker edge, metres (ChArUco only).
        dictionary: ChArUco marker dictionary name in ``cv2.aruco`` (ChArUco only).
    """

    kind: str = "chessboard"
    cols: int = 9
    rows: int = 6
    square_m: float = 0.025
    marker_m: float = 0.018
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.kind not in ("chessboard", "charuco"):
            raise CalibrationError(f"board kind {self.kind!r}: expected chessboard or charuco")
        if self.cols < 3 or self.rows < 3:
            raise CalibrationError("board: cols and rows must be at least 3 squares")
        if not self.square_m > 0:
            raise CalibrationError("board: square_m must be positive (metres)")
        if self.kind == "charuco" and not 0 < self.marker_m < self.square_m:
            raise CalibrationError("board: marker_m must be positive and below square_m")
        if self.kind == "charuco":
            import cv2

            known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
            if self.dictionary not in known:
                raise CalibrationError(
                    f"board dictionary {self.dictionary!r}: expected a cv2.aruco dictionary, "
                    f"e.g. {', '.join(known[:4])}, ..."
                )


def board_object_points(board: BoardSpec) -> np.ndarray:
    """Inner chessboard corners in the board frame, (n, 3) metres, row-major, z = 0."""
    nx, ny = board.cols - 1, board.rows - 1
    grid = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2) * board.square_m
    return np.hstack([grid, np.zeros((len(grid), 1))]).astype(np.float32)


def read_images(
    path: str | os.PathLike[str], max_frames: int | None = None, what: str = "images"
) -> Iterator[tuple[str, np.ndarray | None]]:
    """Grey frames of a folder of images or of a video: ``(name, image (H, W) uint8 or None)``.

    A folder yields its images in name order; a video (``VIDEO_SUFFIXES``) its frames, named
    ``<video>#<index>``. ``max_frames`` keeps at most that many, evenly spaced over the whole
    folder or video. An image that cannot be decoded (corrupt, truncated) yields None.

    Raises:
        CalibrationError: ``path`` is neither, holds no frames, or the video cannot be opened.
    """
    import cv2

    path = Path(path)
    if path.is_file():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise CalibrationError(
                f"{path}: not a folder of {what} or a video ({', '.join(VIDEO_SUFFIXES)})"
            )
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise CalibrationError(f"{path}: cannot open the video")
        try:
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            keep = None
            if max_frames is not None and n > max_frames > 0:
                keep = set(np.linspace(0, n - 1, max_frames).round().astype(int).tolist())
            i = 0
            got = 0
            while True:
                ok, img = cap.read()
                if not ok:
                    break
                if keep is None or i in keep:
                    got += 1
                    gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
                    yield f"{path}#{i}", gray
                i += 1
        finally:
            cap.release()
        if got == 0:
            raise CalibrationError(f"{path}: the video holds no readable frame")
        return
    if not path.is_dir():
        raise CalibrationError(f"{path}: no such folder of {what} or video")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CalibrationError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)}) found")
    if max_frames is not None and len(files) > max_frames > 0:
        files = [files[i] for i in np.linspace(0, len(files) - 1, max_frames).round().astype(int)]
    for f in files:
        yield str(f), cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)


def _read_gray(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CalibrationError(f"{path}: cannot read the image")
    return img


def _find_board(img: np.ndarray, board: BoardSpec) -> tuple[np.ndarray, np.ndarray] | None:
    """(object points (n, 3), image points (n, 2)) of one image, or None if not found."""
    import cv2

    if board.kind == "chessboard":
        size = (board.cols - 1, board.rows - 1)
        ok, corners = cv2.findChessboardCorners(
            img,
            size,
            flags=cv2.CALIB_CB_ADAPTIVE_THRESH
            | cv2.CALIB_CB_NORMALIZE_IMAGE
            | cv2.CALIB_CB_FAST_CHECK,
        )
        if not ok:
            return None
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
        corners = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), criteria)
        return board_object_points(board), corners.reshape(-1, 2).astype(np.float32)
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
    cb = cv2.aruco.CharucoBoard(
        (board.cols, board.rows), board.square_m, board.marker_m, dictionary
    )
    corners, ids, _, _ = cv2.aruco.CharucoDetector(cb).detectBoard(img)
    if ids is None or len(ids) < 6:
        return None
    obj, imgp = cb.matchImagePoints(corners, ids)
    return obj.reshape(-1, 3).astype(np.float32), imgp.reshape(-1, 2).astype(np.float32)


def calibrate_from_images(
    folder: str | os.PathLike[str],
    board: BoardSpec,
    name: str = "camera",
    world_image: str | os.PathLike[str] | None = None,
    min_views: int = 4,
    max_views: int | None = 60,
) -> Camera:
    """Calibrate one camera with ``cv2.calibrateCamera`` from a folder of board images.

    Args:
        folder: a folder of images (PNG/JPG/...) or a video of ``board`` at varied poses, all
            the same size. Images that cannot be read are skipped (and listed in provenance).
        board: the calibration target.
        name: camera name stored in the file.
        world_image: optional image of the same board placed at the rig's world origin; its
            pose sets the extrinsics (world = board frame). Take it with the board fixed and
            every camera of the rig, so all cameras share one world frame.
        min_views: fewest images in which the board must be found.
        max_views: most images used, evenly spaced (a video has hundreds of near-duplicates;
            ``cv2.calibrateCamera`` slows with the count); None = all.
    Returns:
        the calibrated :class:`Camera` (RMS reprojection error in ``rms_reprojection_px``).
    """
    import cv2

    folder = Path(folder)
    obj_pts, img_pts, used, size, first, total, unreadable = [], [], [], None, "", 0, []
    for image, img in read_images(folder, max_views, what="calibration images"):
        total += 1
        if img is None:
            unreadable.append(Path(image).name)
            continue
        if size is None:
            size, first = (img.shape[1], img.shape[0]), Path(image).name
        elif (img.shape[1], img.shape[0]) != size:
            raise CalibrationError(
                f"{image}: image is {img.shape[1]}x{img.shape[0]} px, the first image "
                f"{first} is {size[0]}x{size[1]} px; all must match"
            )
        found = _find_board(img, board)
        if found is not None:
            obj_pts.append(found[0])
            img_pts.append(found[1])
            used.append(Path(image).name)
    if len(used) < min_views:
        raise CalibrationError(
            f"{folder}: the {board.kind} board ({board.cols}x{board.rows} squares) was found "
            f"in {len(used)} of {total} images"
            + (f" ({len(unreadable)} could not be read)" if unreadable else "")
            + f"; at least {min_views} are needed"
        )
    assert size is not None
    rms, K, dist, _, _ = cv2.calibrateCamera(obj_pts, img_pts, size, None, None)
    R = t = None
    if world_image is not None:
        wimg = _read_gray(Path(world_image))
        if (wimg.shape[1], wimg.shape[0]) != size:
            raise CalibrationError(f"{world_image}: image size differs from the calibration set")
        found = _find_board(wimg, board)
        if found is None:
            raise CalibrationError(f"{world_image}: board not found in the world-frame image")
        ok, rvec, tvec = cv2.solvePnP(found[0], found[1], K, dist)
        if not ok:
            raise CalibrationError(f"{world_image}: cannot solve the board pose")
        R_cam_world = cv2.Rodrigues(rvec)[0]
        R = R_cam_world.T
        t = (-R_cam_world.T @ tvec).reshape(3)
    return Camera(
        K=K,
        dist=dist.reshape(-1),
        image_size=size,
        R_world_camera=R,
        t_world_camera_m=t,
        name=name,
        rms_reprojection_px=float(rms),
        provenance={
            "tool": CALIBRATE_TOOL,
            "images": str(folder),
            "views_used": used,
            "views_total": total,
            "views_unreadable": unreadable,
            "board": board.__dict__,
            "world_image": str(world_image) if world_image else None,
            "opencv": cv2.__version__,
        },
    )
