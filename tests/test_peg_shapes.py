"""Peg cross-sections, holes and the convex decompositions (pure NumPy: no MuJoCo)."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_blindfold.peg.meshes import SLOT_DISC_RADIUS, board_visual_meshes
from lerobot_blindfold.peg.shapes import (
    BOARD_HEIGHT,
    BOARD_OUTLINES,
    SHAPES,
    TRAIN_SHAPES,
    UNSEEN_SHAPES,
    board_outline,
    board_pieces,
    check_star_shaped,
    fold_yaw,
    get_shape,
    hole_outline,
    is_convex,
    offset_outline,
    polygon_area,
)

from polygons import inside

CLEARANCE = 0.001


def in_convex(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    e = np.roll(poly, -1, axis=0) - poly
    rel = pts[:, None, :] - poly[None]
    return np.all(e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0] > 0, axis=1)


def test_ten_shapes_and_the_paper_split() -> None:
    assert len(SHAPES) == 10 and len(set(SHAPES)) == 10
    paper = {"circle", "ellipse", "triangle", "square", "rectangle", "hexagon", "star", "plus", "cutout_rectangle"}
    assert paper <= set(SHAPES)
    assert TRAIN_SHAPES == ("hexagon", "star", "square", "plus", "triangle")
    assert set(TRAIN_SHAPES) | set(UNSEEN_SHAPES) == set(SHAPES) and not set(TRAIN_SHAPES) & set(UNSEEN_SHAPES)


def test_unknown_shape_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="blob.*circle"):
        get_shape("blob")


@pytest.mark.parametrize("name", SHAPES)
def test_pieces_are_convex_and_their_union_is_the_outline(name: str) -> None:
    shape = get_shape(name)
    check_star_shaped(shape.outline)
    pts = np.random.default_rng(0).uniform(-0.03, 0.03, size=(20000, 2))
    if shape.cylinder_radius is not None:
        assert shape.pieces == ()
        # the circle's outline (used to cut its hole) is the 32-gon circumscribing the cylinder
        apothem = np.abs(np.linalg.norm((shape.outline + np.roll(shape.outline, -1, 0)) / 2, axis=1))
        np.testing.assert_allclose(apothem, shape.cylinder_radius, rtol=1e-12)
        return
    assert all(is_convex(p) and polygon_area(p) > 0 for p in shape.pieces)
    union = np.any([in_convex(p, pts) for p in shape.pieces], axis=0)
    want = inside(shape.outline, pts)
    disagree = union != want
    # only points within 1e-9 m of the boundary may disagree (none in practice)
    assert disagree.sum() == 0


@pytest.mark.parametrize("name", SHAPES)
def test_hole_is_the_outline_offset_by_the_clearance(name: str) -> None:
    shape = get_shape(name)
    hole = hole_outline(shape, CLEARANCE)
    assert hole.shape == shape.outline.shape
    for i in range(len(hole)):
        a, b = shape.outline[i], shape.outline[(i + 1) % len(hole)]
        e = (b - a) / np.linalg.norm(b - a)
        n = np.array([e[1], -e[0]])
        ha, hb = hole[i], hole[(i + 1) % len(hole)]
        d = hb - ha
        np.testing.assert_allclose(d[0] * e[1] - d[1] * e[0], 0.0, atol=1e-12)  # parallel edges
        np.testing.assert_allclose(n @ (ha - a), CLEARANCE, atol=1e-12)  # exactly `clearance` outward
    assert polygon_area(hole) > polygon_area(shape.outline)


@pytest.mark.parametrize("board", BOARD_OUTLINES)
@pytest.mark.parametrize("name", SHAPES)
def test_board_pieces_tile_the_board_minus_the_hole(name: str, board: str) -> None:
    hole = hole_outline(get_shape(name), CLEARANCE)
    outline = board_outline(board)
    pieces = board_pieces(hole, outline)
    assert len(pieces) == len(hole) and all(is_convex(p) for p in pieces)
    np.testing.assert_allclose(sum(polygon_area(p) for p in pieces), polygon_area(outline) - polygon_area(hole),
                               atol=1e-12)
    h = np.abs(outline).max()
    pts = np.random.default_rng(1).uniform(-h, h, size=(20000, 2))
    count = np.sum([in_convex(p, pts) for p in pieces], axis=0)
    in_hole, on_board = inside(hole, pts), in_convex(outline, pts)
    assert np.all(count[in_hole | ~on_board] == 0), "a board piece reaches into the hole or past the board"
    assert np.all(count[~in_hole & on_board] == 1), "the pieces leave a gap or overlap"


def test_board_outlines() -> None:
    assert polygon_area(board_outline("round")) == pytest.approx(np.pi * 0.06**2, rel=1e-3)
    assert polygon_area(board_outline("square")) == pytest.approx(0.12**2)
    with pytest.raises(ValueError, match=r"board='hex' is not valid; choose one of \['round', 'square'\]"):
        board_outline("hex")


@pytest.mark.parametrize("board", BOARD_OUTLINES)
@pytest.mark.parametrize("name", ["star", "plus", "cutout_rectangle"])
def test_visual_slot_parts_have_the_right_areas(name: str, board: str) -> None:
    hole = hole_outline(get_shape(name), CLEARANCE)
    outline = board_outline(board)
    parts = board_visual_meshes(hole, BOARD_HEIGHT, outline=outline)

    def top_area(verts: np.ndarray, faces: np.ndarray) -> float:
        tri = verts[faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        up = normal[:, 2] > 0
        assert np.all(normal[~up, 2] <= 1e-15)  # no face points down
        return 0.5 * float(normal[up, 2].sum())

    disc = np.pi * SLOT_DISC_RADIUS**2
    floor = polygon_area(offset_outline(hole, 3e-4))  # the floor reaches under the walls
    np.testing.assert_allclose(top_area(*parts["slot_floor"]), floor, rtol=1e-9)
    np.testing.assert_allclose(top_area(*parts["slot_rim"]), disc - polygon_area(hole), rtol=5e-3)
    np.testing.assert_allclose(top_area(*parts["board_outer"]), polygon_area(outline) - disc, rtol=5e-3)


def test_fold_yaw_uses_the_symmetry_period() -> None:
    assert fold_yaw(np.deg2rad(100.0), 90.0) == pytest.approx(np.deg2rad(10.0))
    assert fold_yaw(np.deg2rad(-50.0), 72.0) == pytest.approx(np.deg2rad(22.0))
    assert fold_yaw(1.234, None) == 0.0
