"""The hole mask on any camera: find the board's ArUco markers, estimate its pose, paint the projected disc.

Pure NumPy and OpenCV (no LeRobot), like ``masks.py``; ``steps.MarkerHoleMaskBlindfold`` wraps it.

Per frame ``MarkerHoleMasker.mask``:

1. detects the board's markers (``peg.board_markers.MarkerBoard``: ids, sizes, where the hole is);
2. with at least ``min_markers`` of them, solves the board's pose from all their corners (planar PnP) and
   accepts it when the corners reproject within ``max_reproj_px``;
3. projects the hole's disc (radius + ``margin_mm``, then ``margin_px`` wider) and, with
   ``cover="disc_and_markers"``, every marker square too (markers turn with the board, and on the round board
   they would otherwise tell the operator the hole's yaw);
4. fail-safe: a frame without an accepted pose reuses the last one for ``hold_frames`` frames, the margin
   growing by ``hold_growth_mm`` per frame (the camera moves meanwhile); after that, or before any pose, it
   paints the whole frame (``fallback="frame"``) or the board's disc (``fallback="board"``, still growing).
   The hole is never left bare: when unsure, more is painted, never less.

Everything painted is painted, whatever stands in front of the disc (the peg tip over the hole): a
geometric mask cannot tell an occluder from the slot, unlike the sim's segmentation mask.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from lerobot_blindfold.peg.board_markers import SIM_BOARD, MarkerBoard, dictionary

COVERS = ("disc", "disc_and_markers")
FALLBACKS = ("frame", "board")
SIM_WRIST_FOVY = 60.0  # peg.scene.WRIST_FOVY (not imported: that module loads MuJoCo)
SIM_WRIST_CAMERAS = ("wrist_1", "wrist_2")  # peg.scene.WRIST_CAMERAS, likewise
_DISC_POINTS = 72  # polygon of the projected disc: chords 0.03 mm inside a 35 mm circle
_SHIFT = 4  # fillPoly sub-pixel bits
_EDGE_T = (0.0, 0.25, 0.5, 0.75)


# -- descriptions on disk ---------------------------------------------------------------------------------
def load_board(path: str | Path | None) -> MarkerBoard:
    """The board description in a YAML file (``MarkerBoard.to_dict``'s keys); None: the sim board."""
    if path is None:
        return SIM_BOARD
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"board description {str(path)!r} does not exist; write one with "
                                "`lerobot-blindfold-calibrate board --out=board.yaml` and edit it")
    return MarkerBoard.from_dict(yaml.safe_load(path.read_text()) or {})


def save_board(board: MarkerBoard, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(board.to_dict(), sort_keys=False))


@dataclass(frozen=True)
class Intrinsics:
    """A calibrated camera: image size, 3x3 matrix (OpenCV: pixel centres at integer coordinates), distortion."""

    width: int
    height: int
    matrix: tuple[tuple[float, ...], ...]
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        # Plain floats: equal values compare equal, and YAML writes them.
        object.__setattr__(self, "matrix", tuple(tuple(float(v) for v in row) for row in self.matrix))
        object.__setattr__(self, "dist", tuple(float(v) for v in self.dist))
        if np.asarray(self.matrix).shape != (3, 3) or self.width < 1 or self.height < 1:
            raise ValueError(f"camera intrinsics need a 3x3 camera_matrix and a positive size; got "
                             f"{np.asarray(self.matrix).shape} at {self.width}x{self.height}")

    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> Intrinsics:
        """A distortion-free pinhole with vertical field of view ``fovy_deg`` and square pixels, its principal
        point at the image centre: MuJoCo's cameras exactly (its pixel (r, c) looks through (c + 0.5, r + 0.5))."""
        if not 0 < fovy_deg < 180:
            raise ValueError(f"fovy_deg={fovy_deg!r} must be in (0, 180)")
        f = (height / 2) / np.tan(np.deg2rad(fovy_deg) / 2)
        return cls(int(width), int(height), ((f, 0.0, width / 2 - 0.5), (0.0, f, height / 2 - 0.5), (0.0, 0.0, 1.0)))

    @property
    def k(self) -> np.ndarray:
        return np.array(self.matrix, dtype=np.float64)

    @property
    def d(self) -> np.ndarray:
        return np.array(self.dist, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "camera_matrix": [list(r) for r in self.matrix],
                "dist_coeffs": list(self.dist)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Intrinsics:
        try:
            k = np.asarray(data["camera_matrix"], dtype=np.float64).reshape(3, 3)
            dist = np.asarray(data.get("dist_coeffs", [0.0] * 5), dtype=np.float64).reshape(-1)
            return cls(int(data["width"]), int(data["height"]), tuple(map(tuple, k.tolist())),
                       tuple(dist.tolist()))
        except (KeyError, ValueError, TypeError) as e:
            raise ValueError(f"camera intrinsics need width, height, camera_matrix (3x3) and dist_coeffs; "
                             f"got keys {sorted(data)} ({e})") from e


def load_calibration(path: str | Path) -> dict[str, Intrinsics]:
    """Per camera, its intrinsics from a ``lerobot-blindfold-calibrate camera`` file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file {str(path)!r} does not exist; make it with "
                                "`lerobot-blindfold-calibrate camera --camera=NAME --views=... --out=FILE`")
    data = yaml.safe_load(path.read_text()) or {}
    cams = data.get("cameras", {})
    if not cams:
        raise ValueError(f"calibration file {str(path)!r} holds no cameras (a 'cameras:' mapping)")
    return {str(name): Intrinsics.from_dict(c) for name, c in cams.items()}


def save_calibration(path: str | Path, camera: str, intrinsics: Intrinsics, **extra: Any) -> None:
    """Add (or replace) ``camera`` in the calibration file at ``path``; the other cameras are kept."""
    path = Path(path)
    data = (yaml.safe_load(path.read_text()) or {}) if path.is_file() else {}
    data.setdefault("cameras", {})[camera] = {**intrinsics.to_dict(), **extra}
    path.write_text(yaml.safe_dump(data, sort_keys=False))


# -- the masker ---------------------------------------------------------------------------------------------
@dataclass
class MaskResult:
    """One frame's mask and how it was made."""

    mask: np.ndarray  # (H, W) bool: paint these
    status: str  # "detected", "held", "fallback_frame", "fallback_board"
    markers: int  # markers of the board detected in this frame
    pose: tuple[np.ndarray, np.ndarray] | None  # (rvec, tvec) used, board -> camera (mm); None: whole frame


def make_detector(board: MarkerBoard) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    # Sub-pixel corners: the disc is drawn from them, and an error there is an error in the margin.
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    # One adaptive-threshold window (13 px) instead of OpenCV's three (3, 13, 23): a third of the detection
    # time, and on the benchmark's sim and printed-sheet frames (markers 25-90 px) the same markers are found.
    params.adaptiveThreshWinSizeMin, params.adaptiveThreshWinSizeMax, params.adaptiveThreshWinSizeStep = 13, 13, 10
    return cv2.aruco.ArucoDetector(dictionary(board.dictionary), params)


class MarkerHoleMasker:
    """The marker hole mask of one camera (it keeps that camera's last pose for the fail-safe)."""

    def __init__(self, board: MarkerBoard, intrinsics: Intrinsics, margin_mm: float = 0.5, margin_px: float = 1.0,
                 hold_frames: int = 3, hold_growth_mm: float = 15.0, fallback: str = "frame", min_markers: int = 2,
                 max_reproj_px: float = 2.0, cover: str = "disc_and_markers") -> None:
        if cover not in COVERS:
            raise ValueError(f"cover={cover!r} is not valid; choose one of {list(COVERS)}")
        if fallback not in FALLBACKS:
            raise ValueError(f"fallback={fallback!r} is not valid; choose one of {list(FALLBACKS)}")
        if margin_mm < 0 or margin_px < 0 or hold_frames < 0 or hold_growth_mm < 0 or max_reproj_px <= 0:
            raise ValueError(f"margin_mm={margin_mm}, margin_px={margin_px}, hold_frames={hold_frames}, "
                             f"hold_growth_mm={hold_growth_mm} must be >= 0 and max_reproj_px={max_reproj_px} > 0")
        if not 1 <= min_markers <= len(board.markers):
            raise ValueError(f"min_markers={min_markers} must be in [1, {len(board.markers)}] (the board's markers)")
        self.board, self.intrinsics = board, intrinsics
        self.margin_mm, self.margin_px = float(margin_mm), float(margin_px)
        self.hold_frames, self.hold_growth_mm = int(hold_frames), float(hold_growth_mm)
        self.fallback, self.min_markers, self.max_reproj_px, self.cover = fallback, min_markers, max_reproj_px, cover
        self.detector = make_detector(board)
        self._objects = board.object_points()
        self._k, self._d = intrinsics.k, intrinsics.d
        self._circle = np.stack([np.cos(t := np.linspace(0, 2 * np.pi, _DISC_POINTS, endpoint=False)),
                                 np.sin(t), np.zeros_like(t)], axis=1)
        self.reset()

    def reset(self) -> None:
        """Forget the last pose (a new episode, a moved camera)."""
        self._pose: tuple[np.ndarray, np.ndarray] | None = None
        self._missed = 0  # frames since the last accepted pose

    # -- per frame ------------------------------------------------------------------------------------
    def detect(self, frame: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray] | None, int]:
        """(board pose (rvec, tvec), or None if not accepted; how many board markers were seen)."""
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self.detector.detectMarkers(gray)
        if ids is None:
            return None, 0
        found = [(self._objects[i], c.reshape(4, 2)) for i, c in zip(ids.ravel().tolist(), corners)
                 if i in self._objects]
        if len(found) < self.min_markers:
            return None, len(found)
        obj = np.concatenate([o for o, _ in found])
        img = np.concatenate([c for _, c in found]).astype(np.float64)
        # IPPE: the planar solution, no initial guess to go wrong. solvePnPRefineLM after it moved no pose of
        # the benchmark's frames (same RMS to 1e-4 px) and cost 1 ms a frame, so it is left out.
        ok, rvec, tvec = cv2.solvePnP(obj, img, self._k, self._d, flags=cv2.SOLVEPNP_IPPE)
        if not ok or tvec[2, 0] <= 0:
            return None, len(found)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, self._k, self._d)
        err = np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1)))
        if not err <= self.max_reproj_px:
            return None, len(found)
        return (rvec, tvec), len(found)

    def mask(self, frame: np.ndarray) -> MaskResult:
        h, w = frame.shape[:2]
        if (w, h) != (self.intrinsics.width, self.intrinsics.height):
            raise ValueError(f"frame is {w}x{h} but the camera was calibrated at "
                             f"{self.intrinsics.width}x{self.intrinsics.height}; recalibrate at the recording size")
        pose, seen = self.detect(frame)
        if pose is not None:
            self._pose, self._missed = pose, 0
            return MaskResult(self._paint(h, w, pose, self.board.hole_radius_mm, 0.0), "detected", seen, pose)
        self._missed += 1
        growth = self.hold_growth_mm * self._missed
        if self._pose is not None and self._missed <= self.hold_frames:
            return MaskResult(self._paint(h, w, self._pose, self.board.hole_radius_mm, growth), "held", seen,
                              self._pose)
        if self._pose is not None and self.fallback == "board":
            return MaskResult(self._paint(h, w, self._pose, self.board.board_radius_mm, growth), "fallback_board",
                              seen, self._pose)
        return MaskResult(np.ones((h, w), dtype=bool), "fallback_frame", seen, None)

    # -- drawing ------------------------------------------------------------------------------------------
    def _paint(self, h: int, w: int, pose: tuple[np.ndarray, np.ndarray], radius_mm: float, growth_mm: float
               ) -> np.ndarray:
        rvec, tvec = pose
        extra = self.margin_mm + growth_mm
        centre = np.array([self.board.hole_x_mm, self.board.hole_y_mm, 0.0])
        polygons = [self._circle * (radius_mm + extra) + centre]
        if self.cover == "disc_and_markers":
            for m in self.board.markers:
                corners = self.board.marker_corners(m)
                mid = corners.mean(axis=0)
                grown = mid + (corners - mid) * (1 + 2 * extra / self.board.marker_mm)
                # Four points per edge: a distorted lens bends the square's edges between its corners.
                edges = [grown[i] + (grown[(i + 1) % 4] - grown[i]) * t for i in range(4) for t in _EDGE_T]
                polygons.append(np.column_stack([np.array(edges), np.zeros(len(edges))]))
        # One projection for every polygon (each call has a fixed cost), then split back.
        pts = self._project(np.concatenate(polygons), rvec, tvec)
        if pts is None:  # part of it behind the camera: nothing sensible to draw, paint everything
            return np.ones((h, w), dtype=bool)
        ends = np.cumsum([len(p) for p in polygons])[:-1]
        fixed = [q.reshape(-1, 1, 2) for q in np.split(np.round(pts * (1 << _SHIFT)).astype(np.int32), ends)]
        canvas = np.zeros((h, w), dtype=np.uint8)
        for poly in fixed:  # one by one: fillPoly with several contours leaves their overlaps empty (even-odd)
            cv2.fillConvexPoly(canvas, poly, 1, lineType=cv2.LINE_8, shift=_SHIFT)
        thick = int(np.ceil(2 * self.margin_px))
        if thick:  # margin_px: the outlines drawn that thick widen every polygon by margin_px each side
            cv2.polylines(canvas, fixed, True, 1, thickness=thick, lineType=cv2.LINE_8, shift=_SHIFT)
        return canvas.view(bool)

    def _project(self, points: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray | None:
        rot, _ = cv2.Rodrigues(rvec)
        depth = points @ rot[2] + float(tvec[2, 0])
        if np.any(depth <= 1.0):  # within 1 mm of the camera plane, or behind it
            return None
        pts, _ = cv2.projectPoints(points, rvec, tvec, self._k, self._d)
        # Keep the coordinates in fillPoly's range (a far-off vertex still paints the right side of the frame).
        return np.clip(pts.reshape(-1, 2), -1e5, 1e5)
