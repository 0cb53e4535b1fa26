"""Blindfold masks as pure NumPy functions on HxWxC uint8 frames (what the operator sees, never the data)."""

from __future__ import annotations

import numpy as np


def disc_mask(height: int, width: int, center: tuple[float, float], radius: float) -> np.ndarray:
    """bool (H, W): True inside the filled disc of ``radius`` px around ``center`` = (row, col) in px.

    Pixel (r, c) is inside when its distance to the centre is <= radius, as a filled circle drawn with
    OpenCV is (the authors' GUI); the disc is clipped at the border.
    """
    rows = np.arange(height, dtype=np.float64)[:, None] - center[0]
    cols = np.arange(width, dtype=np.float64)[None, :] - center[1]
    return rows * rows + cols * cols <= radius * radius


def local_view(frame: np.ndarray, center_frac: tuple[float, float], radius_frac: float) -> np.ndarray:
    """Black out everything outside a disc around the agent.

    ``center_frac`` is the agent's (row, col) as fractions of (height, width), so the same state masks a
    64x64 observation and a 512x512 human render alike; the radius is ``radius_frac * min(h, w)``
    (the authors' GUI: 1/8 for maze, 1/6 for heist).
    """
    h, w = frame.shape[:2]
    center = (center_frac[0] * h, center_frac[1] * w)
    keep = disc_mask(h, w, center, radius_frac * min(h, w))
    return np.where(keep[..., None], frame, np.zeros((), dtype=frame.dtype))


def add_noise(frame: np.ndarray, max_noise: int, rng: np.random.Generator) -> np.ndarray:
    """Add per-pixel uniform integer noise U[0, max_noise] to every channel and clip to [0, 255]."""
    if max_noise <= 0:
        return frame.copy()
    noise = rng.integers(0, max_noise, size=frame.shape, endpoint=True, dtype=np.int16)
    return np.minimum(frame.astype(np.int16) + noise, 255).astype(np.uint8)


def fill_mask(frame: np.ndarray, mask: np.ndarray, fill: tuple[int, int, int] = (0, 0, 0)) -> np.ndarray:
    """Paint the pixels where ``mask`` (H, W) is True with ``fill`` (the peg hole mask)."""
    if mask.all():  # a fail-safe's whole frame: 6x faster than indexing every pixel
        return np.broadcast_to(np.asarray(fill, dtype=frame.dtype), frame.shape).copy()
    out = frame.copy()
    out[mask] = np.asarray(fill, dtype=frame.dtype)
    return out
