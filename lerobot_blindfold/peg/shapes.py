"""The ten peg cross-sections, their holes and the exact convex decomposition of peg and board (pure NumPy).

Every outline is a counter-clockwise polygon in metres, in the peg's (and the hole's) own frame, and is
star-shaped about that frame's origin: every edge is seen from the origin. That one property gives both
decompositions used by the scene:

* the hole is the outline offset outward by the clearance (every edge moved out along its normal, corners
  mitred), so the gap between an aligned peg and a wall is exactly the clearance along every edge;
* the board (a disc or a square, ``BOARD_OUTLINES``) minus the hole is tiled exactly by one convex piece per
  hole edge: the piece for edge (v_i, v_i+1) is the board outline, cut to the wedge between the rays
  origin->v_i and origin->v_i+1, cut to the outside of the edge. MuJoCo collides every mesh as its convex hull, so convex pieces are what make a
  non-convex hole (star, plus, cut-out rectangle) exact.

Sizes use ``SCALE`` s = 15 mm (a 30 mm square peg); the table in ``SHAPE_TABLE`` below states each one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCALE = 0.015  # s: the size unit of every cross-section (m)
BOARD_SIZE = 0.12  # the board's diameter (round) or side (square) around the hole (m)
# "round" (default): a disc, so nothing seen around the hole mask tells the hole's yaw; "square": a square
# board turned with the hole, whose edges give the yaw away (as a real square board in a bin would).
BOARD_OUTLINES = ("round", "square")
BOARD_SIDES = 96  # the round board is a regular 96-gon: symmetric under turns of 3.75 deg
BOARD_HEIGHT = 0.03  # board thickness = hole depth; the hole goes through to the table (m)
DEFAULT_CLEARANCE_MM = 1.0  # per side
CIRCLE_SIDES = 32  # the circle's hole (and the ellipse's peg and hole) are regular-ish 32-gons

SHAPE_TABLE = """\
| shape            | peg cross-section (s = 15 mm)                                          | yaw period |
|------------------|-------------------------------------------------------------------------|------------|
| circle           | cylinder r = s (30 mm across); hole: 32-gon with apothem r + clearance  | any        |
| ellipse          | 32-gon on the ellipse with semi-axes 1.3s x 0.75s (39 x 22.5 mm)        | 180 deg    |
| triangle         | equilateral, circumradius 1.25s (side 32.5 mm)                          | 120 deg    |
| square           | 2s x 2s (30 x 30 mm)                                                    | 90 deg     |
| rectangle        | 2.6s x 1.4s (39 x 21 mm)                                                | 180 deg    |
| hexagon          | regular, circumradius 1.05s (27.3 mm across flats)                      | 60 deg     |
| star             | 5 points, outer radius 1.35s, inner radius 0.6s (40.5 mm tip to tip)    | 72 deg     |
| plus             | two bars 2.4s x 0.9s (36 x 13.5 mm) crossed                             | 90 deg     |
| cutout_rectangle | 2.6s x 1.6s (39 x 24 mm) with the +x+y corner (x > 0.5s, y > 0.1s) cut  | 360 deg    |
| trapezoid        | isosceles, bases 2.6s and 1.4s (39, 21 mm), height 1.8s (27 mm)         | 360 deg    |
"""


@dataclass(frozen=True)
class PegShape:
    """One cross-section: ``outline`` (N, 2) CCW, the convex ``pieces`` whose union it is, its symmetry."""

    name: str
    outline: np.ndarray
    pieces: tuple[np.ndarray, ...]
    period_deg: float | None  # yaw symmetry period; None = any yaw fits (the circle)
    cylinder_radius: float | None = None  # the circle's peg is a true cylinder, not its polygon

    def half_width_y(self) -> float:
        """Largest |y| of the section: half the gripper opening that holds it."""
        if self.cylinder_radius is not None:
            return self.cylinder_radius
        return float(np.abs(self.outline[:, 1]).max())

    def circumradius(self) -> float:
        return float(np.linalg.norm(self.outline, axis=1).max())


# -- polygon helpers ---------------------------------------------------------------------------------------
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def polygon_area(poly: np.ndarray) -> float:
    """Signed area (> 0 for counter-clockwise)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def is_convex(poly: np.ndarray, tol: float = 1e-12) -> bool:
    """True when every turn of the CCW polygon is a left turn (or straight)."""
    e = np.roll(poly, -1, axis=0) - poly
    return bool(np.all(_cross(e, np.roll(e, -1, axis=0)) >= -tol))


def clip_halfplane(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Sutherland-Hodgman: keep the part of ``poly`` where normal . p <= offset."""
    if len(poly) == 0:
        return poly
    out: list[np.ndarray] = []
    dist = poly @ normal - offset
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if dist[i] <= 0:
            out.append(poly[i])
        if (dist[i] < 0 < dist[j]) or (dist[j] < 0 < dist[i]):
            t = dist[i] / (dist[i] - dist[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out) if out else np.zeros((0, 2))


def _dedupe(poly: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    keep = np.linalg.norm(poly - np.roll(poly, 1, axis=0), axis=1) > tol
    return poly[keep]


def offset_outline(outline: np.ndarray, distance: float) -> np.ndarray:
    """Move every edge of the CCW polygon outward by ``distance`` and intersect neighbours (mitred corners)."""
    v = np.asarray(outline, dtype=np.float64)
    e = np.roll(v, -1, axis=0) - v
    n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)  # outward for CCW
    c = np.einsum("ij,ij->i", n, v) + distance  # edge i: n_i . p = c_i
    out = np.empty_like(v)
    for i in range(len(v)):
        a, b = i - 1, i  # vertex i joins edge i-1 and edge i
        mat = np.array([n[a], n[b]])
        out[i] = np.linalg.solve(mat, np.array([c[a], c[b]]))
    return out


def check_star_shaped(outline: np.ndarray) -> None:
    """Raise unless the origin sees every edge strictly and every wedge is narrower than 180 degrees."""
    v = np.asarray(outline)
    w = np.roll(v, -1, axis=0)
    if np.any(_cross(v, w) <= 1e-12):
        raise ValueError("outline is not strictly star-shaped about its origin (an edge faces away from it)")
    if polygon_area(v) <= 0:
        raise ValueError("outline must be counter-clockwise")


def board_outline(kind: str = "round", size: float = BOARD_SIZE) -> np.ndarray:
    """The board's convex outer outline, CCW, centred on the hole: a regular ``BOARD_SIDES``-gon inscribed in
    the circle of diameter ``size``, or the ``size`` x ``size`` square."""
    if kind not in BOARD_OUTLINES:
        raise ValueError(f"board={kind!r} is not valid; choose one of {list(BOARD_OUTLINES)}")
    if kind == "round":
        return _regular(BOARD_SIDES, size / 2)
    h = size / 2
    return np.array([[-h, -h], [h, -h], [h, h], [-h, h]])


def board_pieces(hole: np.ndarray, outline: np.ndarray | None = None) -> list[np.ndarray]:
    """Convex pieces, one per hole edge, that tile the board (convex ``outline``, default the round board)
    minus the (star-shaped) hole exactly."""
    check_star_shaped(hole)
    board = board_outline() if outline is None else np.asarray(outline, dtype=np.float64)
    pieces = []
    for i in range(len(hole)):
        a, b = hole[i], hole[(i + 1) % len(hole)]
        poly = board
        # wedge between the rays to a and b: cross(a, p) >= 0 and cross(p, b) >= 0
        poly = clip_halfplane(poly, np.array([a[1], -a[0]]), 0.0)
        poly = clip_halfplane(poly, np.array([-b[1], b[0]]), 0.0)
        # outside of the edge a->b: n . p >= n . a with n the outward normal
        e = b - a
        n = np.array([e[1], -e[0]]) / np.linalg.norm(e)
        poly = clip_halfplane(poly, -n, -float(n @ a))
        poly = _dedupe(poly)
        if len(poly) >= 3 and polygon_area(poly) > 1e-12:
            pieces.append(poly)
    return pieces


def ray_radius(outline: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Distance from the origin to the boundary of a star-shaped polygon along each ray angle."""
    v = np.asarray(outline)
    w = np.roll(v, -1, axis=0)
    u = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (A, 2)
    e = w - v  # (E, 2)
    # solve v + t e = r u  ->  r = cross(v, e) / cross(u, e),  t = cross(v, u) / cross(u, e)
    den = u[:, None, 0] * e[None, :, 1] - u[:, None, 1] * e[None, :, 0]  # (A, E)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = _cross(v, e)[None, :] / den
        t = (v[None, :, 0] * u[:, None, 1] - v[None, :, 1] * u[:, None, 0]) / den
    ok = (np.abs(den) > 1e-15) & (t >= -1e-9) & (t <= 1 + 1e-9) & (r > 0)
    r = np.where(ok, r, np.inf)
    out = r.min(axis=1)
    if not np.all(np.isfinite(out)):
        raise ValueError("a ray from the origin missed the outline: it is not star-shaped about the origin")
    return out


# -- the ten shapes ----------------------------------------------------------------------------------------
def _regular(n: int, radius: float, phase: float = 0.0) -> np.ndarray:
    a = phase + 2 * np.pi * np.arange(n) / n
    return radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def _build(name: str) -> PegShape:
    s = SCALE
    if name == "circle":
        r = s
        # The hole is built from the 32-gon circumscribing the cylinder (apothem r), offset by the clearance.
        outline = _regular(CIRCLE_SIDES, r / np.cos(np.pi / CIRCLE_SIDES), phase=np.pi / CIRCLE_SIDES)
        return PegShape(name, outline, (), None, cylinder_radius=r)
    if name == "ellipse":
        a = 2 * np.pi * np.arange(CIRCLE_SIDES) / CIRCLE_SIDES
        outline = np.stack([1.3 * s * np.cos(a), 0.75 * s * np.sin(a)], axis=1)
        return PegShape(name, outline, (outline,), 180.0)
    if name == "triangle":
        outline = _regular(3, 1.25 * s, phase=np.pi / 2)
        return PegShape(name, outline, (outline,), 120.0)
    if name == "square":
        outline = _box(-s, -s, s, s)
        return PegShape(name, outline, (outline,), 90.0)
    if name == "rectangle":
        outline = _box(-1.3 * s, -0.7 * s, 1.3 * s, 0.7 * s)
        return PegShape(name, outline, (outline,), 180.0)
    if name == "hexagon":
        outline = _regular(6, 1.05 * s)
        return PegShape(name, outline, (outline,), 60.0)
    if name == "star":
        ro, ri = 1.35 * s, 0.6 * s
        tips = _regular(5, ro, phase=np.pi / 2)
        inner = _regular(5, ri, phase=np.pi / 2 + np.pi / 5)  # inner[i] sits between tips i and i+1
        outline = np.empty((10, 2))
        outline[0::2], outline[1::2] = tips, inner
        # Kites (centre, inner before the tip, tip, inner after): convex, and they tile the star exactly.
        kites = tuple(np.array([[0.0, 0.0], inner[i - 1], tips[i], inner[i]]) for i in range(5))
        return PegShape(name, outline, kites, 72.0)
    if name == "plus":
        a, w = 1.2 * s, 0.45 * s
        outline = np.array([
            [w, -w], [a, -w], [a, w], [w, w], [w, a], [-w, a],
            [-w, w], [-a, w], [-a, -w], [-w, -w], [-w, -a], [w, -a],
        ])
        return PegShape(name, outline, (_box(-a, -w, a, w), _box(-w, -a, w, a)), 90.0)
    if name == "cutout_rectangle":
        hx, hy, cx, cy = 1.3 * s, 0.8 * s, 0.5 * s, 0.1 * s
        outline = np.array([[-hx, -hy], [hx, -hy], [hx, cy], [cx, cy], [cx, hy], [-hx, hy]])
        return PegShape(name, outline, (_box(-hx, -hy, cx, hy), _box(cx, -hy, hx, cy)), 360.0)
    if name == "trapezoid":
        b, t, h = 1.3 * s, 0.7 * s, 0.9 * s
        outline = np.array([[-b, -h], [b, -h], [t, h], [-t, h]])
        return PegShape(name, outline, (outline,), 360.0)
    raise ValueError(f"shape={name!r} is not valid; choose one of {list(SHAPES)}")


SHAPES: tuple[str, ...] = (
    "circle", "ellipse", "triangle", "square", "rectangle",
    "hexagon", "star", "plus", "cutout_rectangle", "trapezoid",
)
TRAIN_SHAPES: tuple[str, ...] = ("hexagon", "star", "square", "plus", "triangle")  # the paper's five
UNSEEN_SHAPES: tuple[str, ...] = tuple(s for s in SHAPES if s not in TRAIN_SHAPES)

_CACHE: dict[str, PegShape] = {}


def get_shape(name: str) -> PegShape:
    """The named cross-section (``ValueError`` naming the valid choices otherwise)."""
    if name not in SHAPES:
        raise ValueError(f"shape={name!r} is not valid; choose one of {list(SHAPES)}")
    if name not in _CACHE:
        _CACHE[name] = _build(name)
    return _CACHE[name]


def hole_outline(shape: PegShape, clearance: float) -> np.ndarray:
    """The slot: the peg outline offset outward by ``clearance`` metres per side."""
    if not clearance > 0:
        raise ValueError(f"clearance={clearance!r} m must be > 0")
    return offset_outline(shape.outline, clearance)


def quat_yaw(quat_wxyz: np.ndarray) -> np.ndarray | float:
    """Yaw (rad, about world z) of unit quaternions (w, x, y, z): one (4,) or many (..., 4)."""
    w, x, y, z = np.moveaxis(np.asarray(quat_wxyz, dtype=np.float64), -1, 0)
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return float(yaw) if np.ndim(yaw) == 0 else yaw


def fold_yaw(error: float | np.ndarray, period_deg: float | None) -> float | np.ndarray:
    """Yaw error (rad) folded into [-period/2, period/2) by the shape's symmetry; 0 for the circle."""
    if period_deg is None:
        return np.zeros_like(error) if isinstance(error, np.ndarray) else 0.0
    p = np.deg2rad(period_deg)
    return (error + p / 2) % p - p / 2
