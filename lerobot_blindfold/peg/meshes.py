"""Triangle meshes for the board's visual parts and the convex prisms of the collision pieces.

The visual board is split so that MuJoCo's segmentation render can tell the slot from the rest of the board:

* ``board_outer``: the board (``shapes.board_outline``: a disc by default) minus a disc of radius
  ``SLOT_DISC_RADIUS`` around the hole;
* ``slot_rim``: the top of that disc minus the hole (a thin layer);
* ``slot_wall``: the hole's walls, from the table to the board top;
* ``slot_floor``: a thin plate of the hole's outline on the table (the bottom of the hole).

Each region lies between two boundaries that are star-shaped about the hole origin (the floor's inner one
is the origin itself), so it is meshed as a "radial band": rays at sorted angles (every hole and board
vertex among them) cut it into convex quads. The meshes need not be convex or closed: they are drawn, never
collided (the board's collision geoms are the convex pieces of ``shapes.board_pieces``), so they keep only the
faces a camera above the table can see.
"""

from __future__ import annotations

import numpy as np

from .shapes import board_outline, offset_outline, ray_radius

SLOT_DISC_RADIUS = 0.034  # radius of the disc the hole mask hides (same for every shape, so it leaks nothing)
_DISC_SEGMENTS = 48  # chords 0.07 mm inside the true circle


def band_angles(*outlines: np.ndarray, extra: int = _DISC_SEGMENTS) -> np.ndarray:
    """Sorted ray angles in [0, 2pi): a uniform set and each outline's vertex angles."""
    parts = [2 * np.pi * np.arange(extra) / extra]
    parts += [np.arctan2(o[:, 1], o[:, 0]) for o in outlines]
    a = np.sort(np.mod(np.concatenate(parts), 2 * np.pi))
    keep = np.diff(np.concatenate([a, [a[0] + 2 * np.pi]])) > 1e-9
    return a[keep]


def radial_band(angles: np.ndarray, r_in: np.ndarray, r_out: np.ndarray, z0: float, z1: float,
                faces: tuple[str, ...] = ("top", "bottom", "inner", "outer")) -> tuple[np.ndarray, np.ndarray]:
    """Mesh of {(r, phi): r_in(phi) <= r <= r_out(phi)} x [z0, z1]: the chosen faces, wound outward.

    The boundaries are taken straight between consecutive angles (exact for polygon edges when every
    vertex angle is among ``angles``). Leaving out faces nobody can see saves llvmpipe triangles.
    """
    if np.any(r_out <= r_in) or np.any(r_in < 0):
        raise ValueError("radial band: the outer boundary must lie outside the inner one at every angle")
    n = len(angles)
    c, s = np.cos(angles), np.sin(angles)
    rings = [(r_in, z0), (r_in, z1), (r_out, z0), (r_out, z1)]  # index k*n + j
    verts = np.concatenate([np.stack([r * c, r * s, np.full(n, z)], axis=1) for r, z in rings])
    j = np.arange(n)
    k = (j + 1) % n
    ib, it, ob, ot = 0, n, 2 * n, 3 * n
    quads = {
        "top": (it + j, ot + j, ot + k, it + k),  # +z
        "bottom": (ib + j, ib + k, ob + k, ob + j),
        "inner": (ib + j, it + j, it + k, ib + k),  # facing the centre
        "outer": (ob + j, ob + k, ot + k, ot + j),
    }
    tris = []
    for name in faces:
        a, b, cc, d = quads[name]
        tris += [np.stack([a, b, cc], 1), np.stack([a, cc, d], 1)]
    return verts, np.concatenate(tris)


def prism_vertices(poly: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """The 2N corners of a convex prism (MuJoCo builds the faces as the convex hull)."""
    n = len(poly)
    return np.concatenate([np.column_stack([poly, np.full(n, z0)]), np.column_stack([poly, np.full(n, z1)])])


def board_visual_meshes(hole: np.ndarray, top: float, rim: float = 2e-4, floor: float = 2e-4,
                        disc_radius: float = SLOT_DISC_RADIUS, outline: np.ndarray | None = None
                        ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The four visual parts of a board whose top is at height ``top`` (hole frame, table at z = 0) and whose
    outer ``outline`` is ``shapes.board_outline`` (default: the round board)."""
    board = board_outline() if outline is None else np.asarray(outline, dtype=np.float64)
    hole_r_max = float(np.linalg.norm(hole, axis=1).max())
    if hole_r_max > disc_radius - 1e-3:
        raise ValueError(f"hole reaches {hole_r_max * 1e3:.1f} mm from its centre; the masked disc is only "
                         f"{disc_radius * 1e3:.0f} mm: reduce the clearance")
    floor_outline = offset_outline(hole, 3e-4)  # the floor reaches under the walls: no seam shows the table
    ang = band_angles(hole, floor_outline, board)
    r_hole = ray_radius(hole, ang)
    r_disc = np.full_like(ang, disc_radius)
    r_floor = ray_radius(floor_outline, ang)
    # Only the faces a camera above the table can see (the meshes are drawn, never weighed or collided);
    # neighbouring parts share their edge vertices, so they meet without cracks.
    return {
        "board_outer": radial_band(ang, r_disc, ray_radius(board, ang), 0.0, top, faces=("top", "outer")),
        "slot_rim": radial_band(ang, r_hole, r_disc, top - rim, top, faces=("top",)),
        "slot_wall": radial_band(ang, r_hole, r_disc, 0.0, top, faces=("inner",)),
        "slot_floor": radial_band(ang, np.zeros_like(ang), r_floor, 0.0, floor, faces=("top",)),
    }
