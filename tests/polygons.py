"""Geometry the peg tests check shapes and masks against (an independent point-in-polygon test)."""

from __future__ import annotations

import numpy as np


def inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points strictly inside a polygon (even-odd rule, valid for non-convex ones)."""
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    x0, y0 = poly[:, 0][None], poly[:, 1][None]
    x1, y1 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
    crosses = ((y0 > y) != (y1 > y)) & (x < (x1 - x0) * (y - y0) / (y1 - y0 + 1e-300) + x0)
    return crosses.sum(axis=1) % 2 == 1
