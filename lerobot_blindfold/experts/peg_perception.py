"""Where is the hole? Estimating its centre from the *masked* wrist images alone (the blindfolded expert's eyes).

The operator's images show the slot as a painted disc of known radius (``mask.py``, region "disc") with the
peg in front of it. Each painted pixel is back-projected through the calibrated wrist camera (pose from the
TCP pose in ``agent_pos``) onto the board-top plane; every such point lies inside the disc, because whatever
is seen of the slot is seen through its top. The disc's centre then follows from the support function of
the points, h(theta) = max_p p . u(theta) = c . u(theta) + R, fitted robustly (directions where the peg hides
the rim fall short and are dropped). No pixel reveals the hole's shape or yaw, and none is needed.
"""

from __future__ import annotations

import cv2
import numpy as np

from lerobot_blindfold.peg.meshes import SLOT_DISC_RADIUS
from lerobot_blindfold.peg.scene import WRIST_CAMERAS, WRIST_FOVY, wrist_camera_in_tcp
from lerobot_blindfold.peg.shapes import BOARD_HEIGHT

DARK_MARGIN = 70  # blurred paint lies within this of its darkest; lit surfaces are >= 120 above the paint


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def painted_pixels(image: np.ndarray, dark: int | None = None) -> np.ndarray:
    """(H, W) bool: the largest blob of painted pixels (the mask's black, plus any noise blindfold on top).

    The channels are 3x3-blurred (averaging away per-pixel noise) and thresholded at ``dark``; by default the
    threshold adapts to the noise: the darkest 1 % of pixels (the painted disc, when in view) plus a margin,
    since uniform noise U[0, P] lifts the paint to about P/2 and every lit surface by as much.
    """
    blurred = cv2.blur(image, (3, 3)).max(axis=2)
    if dark is None:
        level = float(np.percentile(blurred, 1))
        if level > 140:  # nothing dark in view
            return np.zeros(image.shape[:2], dtype=bool)
        dark = int(level + DARK_MARGIN)
    n, labels, stats, _ = cv2.connectedComponentsWithStats((blurred < dark).astype(np.uint8), connectivity=4)
    if n <= 1:
        return np.zeros(image.shape[:2], dtype=bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def backproject(mask: np.ndarray, camera: str, tcp_pos: np.ndarray, tcp_mat: np.ndarray,
                z_plane: float = BOARD_HEIGHT) -> tuple[np.ndarray, float]:
    """World xy where each masked pixel's ray meets the plane z = z_plane, and the pixel footprint there (m)."""
    h, w = mask.shape
    f = (h / 2) / np.tan(np.deg2rad(WRIST_FOVY) / 2)
    rows, cols = np.nonzero(mask)
    cam_pos, cam_mat = wrist_camera_in_tcp(camera)
    origin = tcp_pos + tcp_mat @ cam_pos
    rot = tcp_mat @ cam_mat
    dirs = np.stack([(cols + 0.5 - w / 2) / f, (h / 2 - rows - 0.5) / f, -np.ones(len(rows))], axis=1) @ rot.T
    ok = dirs[:, 2] < -1e-6
    t = (z_plane - origin[2]) / dirs[ok, 2]
    points = origin[:2] + t[:, None] * dirs[ok, :2]
    footprint = (origin[2] - z_plane) / f / max(-float(rot[2, 2]), 0.3)
    return points, footprint


def fit_disc(points: np.ndarray, n_dirs: int = 48, tol: float = 0.002) -> tuple[np.ndarray, float, int] | None:
    """(centre, radius, directions used) of the disc whose support function best bounds ``points``."""
    if len(points) < 20:
        return None
    theta = 2 * np.pi * np.arange(n_dirs) / n_dirs
    u = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    h = (points @ u.T).max(axis=0)
    a = np.column_stack([u, np.ones(n_dirs)])
    keep = np.ones(n_dirs, dtype=bool)
    sol = None
    for _ in range(4):
        if keep.sum() < n_dirs // 3:
            return None
        sol = np.linalg.lstsq(a[keep], h[keep], rcond=None)[0]
        resid = h - a @ sol
        keep = resid > -tol  # a hidden stretch of the rim falls short of the disc
    assert sol is not None
    return sol[:2], float(sol[2]), int(keep.sum())


class HoleLocator:
    """Running estimate of the hole centre from successive masked views (closer views weigh more)."""

    def __init__(self, radius: float = SLOT_DISC_RADIUS, dark: int | None = None):
        self.radius, self.dark = radius, dark
        self.reset()

    def reset(self) -> None:
        self._sum = np.zeros(2)
        self._weight = 0.0

    @property
    def estimate(self) -> np.ndarray | None:
        return self._sum / self._weight if self._weight > 0 else None

    def update(self, view: dict, tcp_pos: np.ndarray, tcp_mat: np.ndarray) -> np.ndarray | None:
        """Fold one view's images into the estimate; returns the current estimate (None before any)."""
        points, footprint = [], 1.0
        for cam in WRIST_CAMERAS:
            if cam not in view:
                continue
            pts, footprint = backproject(painted_pixels(np.asarray(view[cam]), self.dark), cam, tcp_pos, tcp_mat)
            points.append(pts)
        if points:
            fit = fit_disc(np.concatenate(points))
            if fit is not None and abs(fit[1] - self.radius) < max(3 * footprint, 0.003):
                weight = 1.0 / footprint**2
                self._sum += weight * fit[0]
                self._weight += weight
        return self.estimate
