"""The hole mask: which wrist-camera pixels show the slot, exactly, from MuJoCo's segmentation render.

The board's visual geometry is split (``meshes.py``) into ``slot_rim`` (the board top within 34 mm of the
hole centre), ``slot_wall`` (the hole's walls) and ``slot_floor`` (its bottom). A pixel is masked when the
surface it shows is one of the chosen parts:

* ``region="disc"`` (default): rim, walls and floor. From above this is a disc of the same radius for every
  shape, so painting it hides the slot's shape and yaw, and still shows where the hole is;
* ``region="slot"``: walls and floor only: exactly the hole's opening (its outline stays visible).

Whatever occludes the slot (the peg) stays visible. The env's own observation is never modified: the
functions here return new arrays for the operator (human or scripted expert); the recorder stores the raw
observation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .scene import WRIST_CAMERAS

if TYPE_CHECKING:
    from .env import PegInsertionEnv

REGIONS = {"disc": ("slot_rim", "slot_wall", "slot_floor"), "slot": ("slot_wall", "slot_floor")}
MASK_SUFFIX = ".hole_mask"  # the key convention of lerobot_blindfold.blindfolds.HoleMaskBlindfold


def _unwrap(env: Any) -> PegInsertionEnv:
    inner = getattr(env, "unwrapped", env)
    if not hasattr(inner, "render_wrist_segmentation"):
        raise TypeError(f"hole masks need a PegInsertionEnv, got {type(inner).__name__}")
    return inner


def slot_geom_ids(env: Any, region: str = "disc") -> np.ndarray:
    """Geom ids of the active shape's slot parts in ``region``."""
    if region not in REGIONS:
        raise ValueError(f"region={region!r} is not valid; choose one of {list(REGIONS)}")
    inner = _unwrap(env)
    parts = inner.scene.ids[inner.shape].slot_geoms
    return np.array([parts[p] for p in REGIONS[region]])


def hole_masks(env: Any, region: str = "disc") -> dict[str, np.ndarray]:
    """Per wrist camera, (S, S) bool: True where the camera sees the slot (in the env's current state)."""
    inner = _unwrap(env)
    ids = slot_geom_ids(inner, region)
    return {cam: np.isin(inner.render_wrist_segmentation(cam), ids) for cam in WRIST_CAMERAS}


def fill(image: np.ndarray, mask: np.ndarray, color: tuple[int, int, int] = (0, 0, 0)) -> np.ndarray:
    """A copy of ``image`` with the masked pixels painted ``color``."""
    out = np.array(image, copy=True)
    out[mask] = np.asarray(color, dtype=out.dtype)
    return out


def masked_images(env: Any, obs: dict[str, Any], region: str = "disc", color: tuple[int, int, int] = (0, 0, 0)
                  ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(masked copies of ``obs["pixels"]``, the boolean mask per camera). ``obs`` is left untouched."""
    if "pixels" not in obs:
        raise KeyError("the observation has no 'pixels': make the env with obs_type='pixels_agent_pos'")
    masks = hole_masks(env, region)
    return {cam: fill(obs["pixels"][cam], masks[cam], color) for cam in WRIST_CAMERAS}, masks


def operator_view(env: Any, obs: dict[str, Any], with_render: bool = False, region: str = "disc"
                  ) -> dict[str, Any]:
    """The operator's view before any blindfold step, in the layout the blindfold steps expect.

    Flat keys: ``wrist_1``, ``wrist_2`` (copies of the images), ``wrist_1.hole_mask``, ``wrist_2.hole_mask``
    (bool masks for ``HoleMaskBlindfold`` to paint and drop), ``agent_pos`` (a copy), ``shape`` (the peg
    the operator holds) and, with ``with_render``, ``render`` (the front view, for a human's window).
    """
    if "pixels" not in obs:
        raise KeyError("the observation has no 'pixels': make the env with obs_type='pixels_agent_pos'")
    masks = hole_masks(env, region)
    view: dict[str, Any] = {}
    for cam in WRIST_CAMERAS:
        view[cam] = np.array(obs["pixels"][cam], copy=True)
        view[cam + MASK_SUFFIX] = masks[cam]
    view["agent_pos"] = np.array(obs["agent_pos"], copy=True)
    view["shape"] = _unwrap(env).shape
    if with_render:
        view["render"] = _unwrap(env).render()
    return view


def apply_hole_mask(view: dict[str, Any], color: tuple[int, int, int] = (0, 0, 0)) -> dict[str, Any]:
    """Paint each ``<cam>`` of an ``operator_view`` with its ``<cam>.hole_mask`` and drop the masks (the same
    as ``HoleMaskBlindfold``, without LeRobot: for tests, benchmarks and the teleop window)."""
    out = dict(view)
    for cam in WRIST_CAMERAS:
        mask = out.pop(cam + MASK_SUFFIX, None)
        if mask is not None:
            out[cam] = fill(out[cam], mask, color)
    return out
