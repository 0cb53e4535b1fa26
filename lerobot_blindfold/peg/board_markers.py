"""Fiducial markers on the peg board: the board description shared by the sim's board and a real, printed one.

A ``MarkerBoard`` says where square ArUco markers lie on the board and where the hole's disc is, in one
planar *board frame*: x, y in mm on the board top, z out of the board (toward the cameras). Knowing the
board's pose in a camera frame (``blindfolds.markers`` estimates it from the markers) places the disc in the
image without any segmentation, so the same hole mask works on a real camera.

``SIM_BOARD`` is the sim board's layout (``--env.board_markers=true``): eight 20 mm markers on a ring
between the painted disc (34 mm, ``meshes.SLOT_DISC_RADIUS``) and the edge of the 120 mm board, each turned
with its ring position so that no corner leaves the board. Printing it (``lerobot-blindfold-calibrate
sheet``) gives the same board for a real robot. The board frame is the hole's frame at the board top.

Pure NumPy and OpenCV: the simulator draws the markers from here, LeRobot never comes in.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

# OpenCV's predefined dictionaries that make sense here: ArUco 4x4 (fastest to detect, the default), 5x5,
# 6x6, and the AprilTag families (slower to detect, fewer false positives).
DICTIONARIES = ("DICT_4X4_50", "DICT_4X4_100", "DICT_5X5_50", "DICT_5X5_100", "DICT_6X6_50",
                "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h11")


@dataclass(frozen=True)
class Marker:
    """One square marker: its id in the dictionary, its centre (mm) and its turn (deg, CCW) in the board frame.

    At yaw 0 the marker's top edge (as OpenCV draws it) faces +y of the board frame.
    """

    id: int
    x_mm: float
    y_mm: float
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class MarkerBoard:
    """Markers and the hole's disc on one board (see the module docstring for the frame)."""

    markers: tuple[Marker, ...]
    dictionary: str = "DICT_4X4_50"
    marker_mm: float = 20.0
    """Side of every marker's black square, border included (what OpenCV measures)."""
    hole_x_mm: float = 0.0
    hole_y_mm: float = 0.0
    hole_radius_mm: float = 34.0
    """Radius of the disc that is painted over the hole (the sim's region="disc": the same for every shape)."""
    board_radius_mm: float = 60.0
    """Radius of a disc around the hole that holds the whole board (the ``board`` fail-safe paints it)."""
    bits: dict[int, np.ndarray] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.dictionary not in DICTIONARIES:
            raise ValueError(f"marker dictionary {self.dictionary!r} is not valid; choose one of {list(DICTIONARIES)}")
        if not self.markers:
            raise ValueError("a marker board needs at least one marker")
        size = dictionary(self.dictionary).bytesList.shape[0]
        ids = [m.id for m in self.markers]
        bad = [i for i in ids if not 0 <= i < size]
        if bad or len(set(ids)) != len(ids):
            raise ValueError(f"marker ids {ids} must be distinct and in [0, {size}) for {self.dictionary}")
        if not self.marker_mm > 0 or not self.hole_radius_mm > 0 or not self.board_radius_mm > self.hole_radius_mm:
            raise ValueError(f"marker_mm={self.marker_mm}, hole_radius_mm={self.hole_radius_mm} must be > 0 and "
                             f"board_radius_mm={self.board_radius_mm} > hole_radius_mm")
        centre = np.array([self.hole_x_mm, self.hole_y_mm])
        for m in self.markers:
            if _distance_to_square(self.marker_corners(m), centre) < self.hole_radius_mm:
                raise ValueError(f"marker {m.id} at ({m.x_mm}, {m.y_mm}) mm reaches into the hole's disc "
                                 f"(radius {self.hole_radius_mm} mm): it would be painted over")

    # -- geometry (board frame, mm) -----------------------------------------------------------------
    def marker_corners(self, marker: Marker) -> np.ndarray:
        """(4, 2) corners in OpenCV's detection order: top-left, top-right, bottom-right, bottom-left."""
        h = self.marker_mm / 2
        local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        return local @ _rot(marker.yaw_deg).T + [marker.x_mm, marker.y_mm]

    def object_points(self) -> dict[int, np.ndarray]:
        """Per marker id, its (4, 3) corners in the board frame (mm, z = 0), for solvePnP."""
        return {m.id: np.column_stack([self.marker_corners(m), np.zeros(4)]) for m in self.markers}

    def marker_bits(self, marker_id: int) -> np.ndarray:
        """(n, n) bool, True where the marker is black, border included (row 0 is the marker's top)."""
        if marker_id not in self.bits:
            d = dictionary(self.dictionary)
            n = d.markerSize + 2
            img = cv2.aruco.generateImageMarker(d, marker_id, n, borderBits=1)
            self.bits[marker_id] = img < 128
        return self.bits[marker_id]

    def black_cells(self, marker: Marker) -> np.ndarray:
        """(K, 4, 2) board-frame corners (mm, CCW seen from +z) of the marker's black cells."""
        bits = self.marker_bits(marker.id)
        n = bits.shape[0]
        cell = self.marker_mm / n
        rows, cols = np.nonzero(bits)
        x0 = (cols - n / 2) * cell
        y1 = (n / 2 - rows) * cell  # row 0 is the top: the largest y
        quads = np.stack([np.stack([x0, y1 - cell], 1), np.stack([x0 + cell, y1 - cell], 1),
                          np.stack([x0 + cell, y1], 1), np.stack([x0, y1], 1)], axis=1)
        return quads @ _rot(marker.yaw_deg).T + [marker.x_mm, marker.y_mm]

    def to_dict(self) -> dict:
        """A plain dict (the YAML board description)."""
        return {
            "dictionary": self.dictionary, "marker_mm": self.marker_mm,
            "hole_x_mm": self.hole_x_mm, "hole_y_mm": self.hole_y_mm, "hole_radius_mm": self.hole_radius_mm,
            "board_radius_mm": self.board_radius_mm,
            "markers": [{"id": m.id, "x_mm": m.x_mm, "y_mm": m.y_mm, "yaw_deg": m.yaw_deg} for m in self.markers],
        }

    @classmethod
    def from_dict(cls, data: dict) -> MarkerBoard:
        known = {"dictionary", "marker_mm", "hole_x_mm", "hole_y_mm", "hole_radius_mm", "board_radius_mm", "markers"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"board description has unknown keys {unknown}; valid keys: {sorted(known)}")
        if "markers" not in data:
            raise ValueError("board description has no 'markers' list (each: {id, x_mm, y_mm, yaw_deg})")
        markers = tuple(Marker(int(m["id"]), float(m["x_mm"]), float(m["y_mm"]), float(m.get("yaw_deg", 0.0)))
                        for m in data["markers"])
        rest = {k: (str(v) if k == "dictionary" else float(v)) for k, v in data.items() if k != "markers"}
        return cls(markers=markers, **rest)


def dictionary(name: str) -> cv2.aruco.Dictionary:
    if name not in DICTIONARIES:
        raise ValueError(f"marker dictionary {name!r} is not valid; choose one of {list(DICTIONARIES)}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def _rot(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _distance_to_square(corners: np.ndarray, point: np.ndarray) -> float:
    """Distance from ``point`` to the convex quad ``corners`` (0 inside it)."""
    edges = np.roll(corners, -1, axis=0) - corners
    rel = point - corners
    cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
    if np.all(cross >= 0) or np.all(cross <= 0):
        return 0.0
    t = np.clip(np.sum(rel * edges, axis=1) / np.sum(edges * edges, axis=1), 0.0, 1.0)
    return float(np.min(np.linalg.norm(rel - t[:, None] * edges, axis=1)))


def ring_board(n: int = 8, radius_mm: float = 47.5, marker_mm: float = 20.0, first_deg: float = 22.5) -> MarkerBoard:
    """``n`` markers (ids 0..n-1) evenly on a ring around the hole, each turned with its ring angle."""
    markers = []
    for k in range(n):
        a = first_deg + 360.0 * k / n
        x, y = radius_mm * np.cos(np.deg2rad(a)), radius_mm * np.sin(np.deg2rad(a))
        markers.append(Marker(k, round(float(x), 4), round(float(y), 4), round(a - 90.0, 4)))  # top faces outward
    return MarkerBoard(markers=tuple(markers), marker_mm=marker_mm)


# Inner edges 37.5 mm from the hole centre (3.5 mm of plain board, one cell, outside the 34 mm disc: the quiet
# zone the detector needs), outer corners at 58.4 mm (inside the 120 mm round board and the square one).
SIM_BOARD = ring_board()
MARKER_LIFT = 1e-4  # the sim's marker cells float this far above the board top (m): no z-fighting, no shadow


def marker_cell_mesh(board: MarkerBoard = SIM_BOARD, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) in m, faces (F, 3)): every black cell of every marker as two triangles facing +z, at
    height ``z`` in the board frame; one drawn-only mesh for the sim (the ArUco image without a texture)."""
    quads = np.concatenate([board.black_cells(m) for m in board.markers]) * 1e-3
    quads -= np.array([board.hole_x_mm, board.hole_y_mm]) * 1e-3  # the sim board's frame is the hole's
    verts = np.concatenate([quads.reshape(-1, 2), np.full((quads.shape[0] * 4, 1), z)], axis=1)
    base = 4 * np.arange(quads.shape[0])[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
    return verts, faces
