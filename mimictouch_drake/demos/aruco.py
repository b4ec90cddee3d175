"""Fingertip tracking with an ArUco marker: detection, pose estimation, and synthetic frames.

Frames (OpenCV's): the camera frame C has x right, y down, z forward (into the scene). The marker frame
M has its origin at the marker's centre, x towards the marker image's right edge, y towards its top
edge, z out of the printed face (towards a camera that sees it). The four corners, in the order
`cv2.aruco.ArucoDetector` reports them (the marker image's top-left, top-right, bottom-right,
bottom-left), are (-L/2, L/2, 0), (L/2, L/2, 0), (L/2, -L/2, 0), (-L/2, -L/2, 0) in M, with L the side
of the black square (`marker_length_m`), which is what `cv2.SOLVEPNP_IPPE_SQUARE` expects.
`estimate_marker_poses` returns X_CM; the fingertip frame F follows as X_CF = X_CM X_FM^-1, with X_FM
(`X_fingertip_marker`, the marker in the fingertip frame) from the intrinsics file.

Pixel coordinates are OpenCV's: integer values at pixel centres, so a marker filling pixels 100..159
has its corners at 99.5 and 159.5.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from mimictouch_drake.files import ReadJsonObject


class ArucoError(ValueError):
    """Bad camera intrinsics or marker settings."""


@dataclass
class CameraIntrinsics:
    fx: float  # focal length in pixels along x
    fy: float  # focal length in pixels along y
    cx: float  # principal point, pixels
    cy: float
    marker_length_m: float  # side of the marker's black square, m
    width: int = 320  # image size, pixels (the paper's RealSense stream: 320 x 240)
    height: int = 240
    distortion: list = field(default_factory=lambda: [0.0] * 5)  # OpenCV (k1, k2, p1, p2[, k3 ...])
    aruco_dictionary: str = "DICT_4X4_50"  # a cv2.aruco predefined dictionary name
    marker_id: int | None = None  # the fingertip marker's id; None: the only marker seen
    X_fingertip_marker: np.ndarray = field(default_factory=lambda: np.eye(4))  # X_FM

    def __post_init__(self):
        for name in ("fx", "fy", "marker_length_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ArucoError(f"{name}: expected a positive number, got {v!r}")
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v)):
                raise ArucoError(f"{name}: expected a number of pixels, got {v!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v > 0):
                raise ArucoError(f"{name}: expected a positive integer, got {v!r}")
        d = np.asarray(self.distortion, dtype=float)
        if d.ndim != 1 or len(d) not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
            raise ArucoError(f"distortion: expected 4, 5, 8, 12 or 14 OpenCV coefficients, got "
                             f"{self.distortion!r}")
        self.distortion = d.tolist()
        if not (isinstance(self.aruco_dictionary, str)
                and self.aruco_dictionary.startswith("DICT_")
                and hasattr(cv2.aruco, self.aruco_dictionary)):
            raise ArucoError(f"aruco_dictionary: expected a cv2.aruco name such as 'DICT_4X4_50', got "
                             f"{self.aruco_dictionary!r}")
        if self.marker_id is not None and not (isinstance(self.marker_id, int) and self.marker_id >= 0):
            raise ArucoError(f"marker_id: expected a non-negative integer or null, got {self.marker_id!r}")
        X = np.asarray(self.X_fingertip_marker, dtype=float)
        if X.shape != (4, 4) or not np.allclose(X[3], [0, 0, 0, 1]) \
                or not np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-6) \
                or not np.isclose(np.linalg.det(X[:3, :3]), 1.0, atol=1e-6):
            raise ArucoError("X_fingertip_marker: expected a 4x4 rigid transform")
        self.X_fingertip_marker = X

    @property
    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def dictionary(self) -> cv2.aruco.Dictionary:
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.aruco_dictionary))

    def to_json(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width,
                "height": self.height, "distortion": list(self.distortion),
                "marker_length_m": self.marker_length_m, "aruco_dictionary": self.aruco_dictionary,
                "marker_id": self.marker_id,
                "X_fingertip_marker": np.asarray(self.X_fingertip_marker).tolist()}


def load_intrinsics(path: str | Path) -> CameraIntrinsics:
    """Reads `camera_intrinsics.json` (the keys of `CameraIntrinsics`); errors name the file and key."""
    path = Path(path)
    data = ReadJsonObject(path, ArucoError, "camera intrinsics")
    known = set(CameraIntrinsics.__dataclass_fields__)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ArucoError(f"{path}: unknown keys {unknown}; expected some of {sorted(known)}")
    missing = sorted({"fx", "fy", "cx", "cy", "marker_length_m"} - set(data))
    if missing:
        raise ArucoError(f"{path}: missing keys {missing}")
    try:
        return CameraIntrinsics(**data)
    except (ArucoError, TypeError, ValueError) as e:
        raise ArucoError(f"{path}: {e}") from None


def marker_corners(marker_length_m: float) -> np.ndarray:
    """(4,3) corners in the marker frame, in the detector's order (module docstring)."""
    h = marker_length_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def make_detector(intrinsics: CameraIntrinsics) -> cv2.aruco.ArucoDetector:
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(intrinsics.dictionary(), parameters)


def detect_marker_pose(image: np.ndarray, intrinsics: CameraIntrinsics,
                      detector: cv2.aruco.ArucoDetector | None = None) -> np.ndarray | None:
    """X_CM (4x4) of the fingertip marker in one image (gray or BGR), or None when it is not seen."""
    detector = detector or make_detector(intrinsics)
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None or len(ids) == 0:
        return None
    ids = ids.ravel()
    if intrinsics.marker_id is not None:
        hits = np.flatnonzero(ids == intrinsics.marker_id)
        if len(hits) == 0:
            return None
        index = int(hits[0])
    elif len(ids) == 1:
        index = 0
    else:
        raise ArucoError(f"marker_id: {len(ids)} markers seen (ids {sorted(ids.tolist())}); set "
                         "marker_id in the intrinsics to say which is the fingertip's")
    ok, rvec, tvec = cv2.solvePnP(marker_corners(intrinsics.marker_length_m),
                                  corners[index].reshape(4, 2).astype(np.float64),
                                  intrinsics.camera_matrix, np.asarray(intrinsics.distortion),
                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return None
    X = np.eye(4)
    X[:3, :3] = cv2.Rodrigues(rvec)[0]
    X[:3, 3] = tvec.ravel()
    return X


def estimate_marker_poses(frames: Iterable[tuple[float, np.ndarray]],
                          intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Marker poses X_CM in a sequence of `(time, image)` frames.

    Returns (times (K,), poses (K,4,4)) for the K frames where the marker was found, and the caller
    decides what to do about the others (`ingest_recording` reports them)."""
    detector = make_detector(intrinsics)
    times, poses = [], []
    for t, image in frames:
        X = detect_marker_pose(image, intrinsics, detector)
        if X is not None:
            times.append(float(t))
            poses.append(X)
    return np.array(times, dtype=float), np.array(poses, dtype=float).reshape(-1, 4, 4)


def render_marker_image(X_CM: np.ndarray, intrinsics: CameraIntrinsics, *, marker_id: int = 0,
                        background: int = 110, supersample: int = 4, bits_px: int = 40) -> np.ndarray:
    """A gray (height, width) uint8 image of the marker (on a white margin one bit wide, like a printed
    marker) at pose X_CM, on a plain background; no distortion is applied.

    Rendered `supersample` times larger by a homography from the marker image's corners to the
    projections of the 3D corners, then area-averaged down, so edges are anti-aliased."""
    dictionary = intrinsics.dictionary()
    side_bits = dictionary.markerSize + 2  # the black border is one bit wide
    side = side_bits * bits_px
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, side, borderBits=1)
    margin = bits_px
    paper = np.full((side + 2 * margin, side + 2 * margin), 255, np.uint8)
    paper[margin:margin + side, margin:margin + side] = marker
    # 3D corners of the paper (marker plus margin) in M, in the marker image's corner order.
    L = intrinsics.marker_length_m * (side + 2 * margin) / side
    corners_M = marker_corners(L)
    p_C = corners_M @ X_CM[:3, :3].T + X_CM[:3, 3]
    if np.any(p_C[:, 2] <= 1e-3):
        raise ArucoError("render_marker_image: the marker is behind the camera")
    u = intrinsics.fx * p_C[:, 0] / p_C[:, 2] + intrinsics.cx
    v = intrinsics.fy * p_C[:, 1] / p_C[:, 2] + intrinsics.cy
    s = supersample
    dst = np.stack([s * u + (s - 1) / 2.0, s * v + (s - 1) / 2.0], axis=1).astype(np.float32)
    n = paper.shape[0]
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    big = cv2.warpPerspective(paper, H, (intrinsics.width * s, intrinsics.height * s),
                              flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=background)
    return cv2.resize(big, (intrinsics.width, intrinsics.height), interpolation=cv2.INTER_AREA)
