"""Blindfolds as LeRobot processor steps (registered, serialisable, composable in a pipeline).

They transform the *operator's* observation: the frames a human or a scripted expert is shown. The recorder
and the robot wrapper keep a separate, unmasked copy for the dataset, so no step here can touch recorded data.
Images are HxWx3 uint8 NumPy arrays (the operator's views); ``image_keys=None`` means every such array.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry

from lerobot_blindfold.peg.board_markers import SIM_BOARD, MarkerBoard

from .markers import Intrinsics, MarkerHoleMasker, MaskResult
from .masks import add_noise, fill_mask, local_view


def _image_keys(observation: dict[str, Any], keys: list[str] | None) -> list[str]:
    if keys is not None:
        missing = [k for k in keys if k not in observation]
        if missing:
            raise KeyError(f"blindfold image keys {missing} not in the observation; present: {sorted(observation)}")
        return list(keys)
    return [
        k for k, v in observation.items()
        if isinstance(v, np.ndarray) and v.dtype == np.uint8 and v.ndim == 3 and v.shape[-1] == 3
    ]


class _Blindfold(ObservationProcessorStep):
    """Shared plumbing: features pass through unchanged (a mask never changes a shape)."""

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


@ProcessorStepRegistry.register("blindfold_none")
@dataclass
class NoBlindfold(_Blindfold):
    """The operator sees everything (the informed expert's condition)."""

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        return observation

    def get_config(self) -> dict[str, Any]:
        return {}


@ProcessorStepRegistry.register("blindfold_local_view")
@dataclass
class LocalViewBlindfold(_Blindfold):
    """Everything outside a disc around the agent turns black (maze and heist).

    The disc is centred on ``observation[center_key]``, the agent's (row, col) as fractions of the frame,
    which the env computes from the game state; its radius is ``radius * min(h, w)`` px.
    """

    radius: float
    """Disc radius as a fraction of the frame's shorter side (``LocalViewConfig`` gives the games' defaults)."""
    center_key: str = "agent_center"
    """Observation key holding the agent's (row, col) as fractions of height and width."""
    image_keys: list[str] | None = None
    """Frames to mask; None masks every HxWx3 uint8 array in the observation."""

    def __post_init__(self) -> None:
        # The one check of a local-view radius (LocalViewConfig and the experiment's arms build this step).
        # inf would be stored as Infinity in meta/blindfold.json, which is not JSON; a disc wider than the frame
        # (e.g. 10) already hides nothing.
        if not (isinstance(self.radius, (int, float)) and math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"--blindfold.radius={self.radius!r} must be a finite number > 0 (a fraction of the "
                             "frame width), or left out for the game's default")

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        if self.center_key not in observation:
            raise KeyError(
                f"local_view needs the agent position under {self.center_key!r}; present: {sorted(observation)}"
            )
        center = tuple(float(v) for v in np.asarray(observation[self.center_key]).reshape(2))
        for key in _image_keys(observation, self.image_keys):
            observation[key] = local_view(observation[key], center, self.radius)
        # What an operator knows about the view: the lit disc's size (its centre is already there).
        observation["view_radius"] = np.float64(self.radius)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {"radius": self.radius, "center_key": self.center_key, "image_keys": self.image_keys}


@ProcessorStepRegistry.register("blindfold_noise")
@dataclass
class NoiseBlindfold(_Blindfold):
    """Per-pixel uniform noise U[0, max_noise] added to every channel, clipped (the paper: 0, 100, 170, 200)."""

    max_noise: int = 100
    """Largest noise value P added to a pixel channel (0..255)."""
    seed: int = 0
    """Seed of the noise; ``reset()`` restarts it, so an episode's noise is reproducible."""
    image_keys: list[str] | None = None
    """Frames to perturb; None perturbs every HxWx3 uint8 array in the observation."""
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0 <= self.max_noise <= 255:
            raise ValueError(f"noise max_noise={self.max_noise!r} must be in [0, 255]")
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        for key in _image_keys(observation, self.image_keys):
            observation[key] = add_noise(observation[key], self.max_noise, self._rng)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {"max_noise": self.max_noise, "seed": self.seed, "image_keys": self.image_keys}


@ProcessorStepRegistry.register("blindfold_hole_mask")
@dataclass
class HoleMaskBlindfold(_Blindfold):
    """Paint the target hole's pixels (peg insertion), given per-camera boolean masks in the observation.

    The env provides ``observation[key + mask_suffix]`` (H, W) bool from MuJoCo's segmentation render, so the
    mask is exact; the mask arrays are removed from the operator's observation afterwards.
    """

    fill: tuple[int, int, int] = (0, 0, 0)
    """RGB colour painted over the hole."""
    mask_suffix: str = ".hole_mask"
    """Suffix of the mask key next to each image key."""
    image_keys: list[str] | None = None
    """Frames to mask; None masks every HxWx3 uint8 array that has a mask next to it."""

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        keys = _image_keys(observation, self.image_keys)
        for key in keys:
            mask_key = key + self.mask_suffix
            if mask_key not in observation:
                if self.image_keys is not None:
                    raise KeyError(f"hole_mask needs {mask_key!r} next to {key!r}; present: {sorted(observation)}")
                continue
            observation[key] = fill_mask(observation[key], np.asarray(observation.pop(mask_key), dtype=bool),
                                         self.fill)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {"fill": list(self.fill), "mask_suffix": self.mask_suffix, "image_keys": self.image_keys}


@ProcessorStepRegistry.register("blindfold_marker_hole_mask")
@dataclass
class MarkerHoleMaskBlindfold(_Blindfold):
    """The hole mask from the board's fiducial markers (``markers.py``): any camera, no segmentation needed.

    Per camera image: detect the markers, estimate the board pose, paint the hole's disc (and the marker
    squares); when no pose is found, hold the last one for a few frames, then paint the whole frame (or the
    board's disc). An image it has no intrinsics for is painted whole: without them the disc cannot be placed.
    Sim masks (``<cam>.hole_mask``) in the observation are dropped unread, so the real path is what runs.
    """

    board: dict[str, Any] | None = None
    """The board description (``MarkerBoard.to_dict``); None: the sim board (``peg.board_markers.SIM_BOARD``)."""
    cameras: dict[str, dict[str, Any]] | None = None
    """Per image key, calibrated intrinsics (``markers.Intrinsics.to_dict``)."""
    fovy_deg: float | None = None
    """For image keys without calibrated intrinsics (and in ``fovy_keys``): a distortion-free pinhole with this
    vertical field of view, centred (MuJoCo's cameras)."""
    fovy_keys: list[str] | None = None
    """Image keys ``fovy_deg`` applies to; None: every key."""
    margin_mm: float = 0.5
    margin_px: float = 1.0
    hold_frames: int = 3
    hold_growth_mm: float = 15.0
    fallback: str = "frame"
    min_markers: int = 2
    max_reproj_px: float = 2.0
    cover: str = "disc_and_markers"
    fill: tuple[int, int, int] = (0, 0, 0)
    """RGB colour painted over the hole."""
    image_keys: list[str] | None = None
    """Frames to mask; None: every HxWx3 uint8 array in the observation."""
    mask_suffix: str = ".hole_mask"
    """Sim masks with this suffix are dropped from the operator's observation (never used)."""
    _maskers: dict[str, Any] = field(default_factory=dict, init=False, repr=False)
    last: dict[str, Any] = field(default_factory=dict, init=False, repr=False)
    """Per image key, the last frame's ``markers.MaskResult`` (status, markers seen, pose): for tests and logs."""

    def __post_init__(self) -> None:
        self._board = SIM_BOARD if self.board is None else MarkerBoard.from_dict(dict(self.board))
        self.fill = tuple(int(c) for c in self.fill)
        self._new_masker(Intrinsics.from_fovy(60.0, 64, 64))  # checks every setting now, before any frame
        self._maskers = {}
        self.last = {}

    def reset(self) -> None:
        for masker in self._maskers.values():
            if masker is not None:
                masker.reset()

    def _masker(self, key: str, frame: np.ndarray) -> MarkerHoleMasker | None:
        if key not in self._maskers:
            if self.cameras and key in self.cameras:
                intrinsics = Intrinsics.from_dict(self.cameras[key])
            elif self.fovy_deg is not None and (self.fovy_keys is None or key in self.fovy_keys):
                intrinsics = Intrinsics.from_fovy(self.fovy_deg, frame.shape[1], frame.shape[0])
            else:
                logging.warning("marker_hole_mask has no intrinsics for camera %r (calibrated: %s): its frames are "
                                "painted whole", key, sorted(self.cameras or {}))
                intrinsics = None
            self._maskers[key] = None if intrinsics is None else self._new_masker(intrinsics)
        return self._maskers[key]

    def _new_masker(self, intrinsics: Intrinsics) -> MarkerHoleMasker:
        return MarkerHoleMasker(
            self._board, intrinsics, margin_mm=self.margin_mm, margin_px=self.margin_px,
            hold_frames=self.hold_frames, hold_growth_mm=self.hold_growth_mm, fallback=self.fallback,
            min_markers=self.min_markers, max_reproj_px=self.max_reproj_px, cover=self.cover)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        for key in [k for k in observation if isinstance(k, str) and k.endswith(self.mask_suffix)]:
            del observation[key]
        for key in _image_keys(observation, self.image_keys):
            frame = observation[key]
            masker = self._masker(key, frame)
            if masker is None:
                result = MaskResult(np.ones(frame.shape[:2], dtype=bool), "no_intrinsics", 0, None)
            else:
                result = masker.mask(frame)
            self.last[key] = result
            observation[key] = fill_mask(frame, result.mask, self.fill)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {
            "board": self._board.to_dict(), "cameras": self.cameras, "fovy_deg": self.fovy_deg,
            "fovy_keys": self.fovy_keys, "margin_mm": self.margin_mm, "margin_px": self.margin_px,
            "hold_frames": self.hold_frames, "hold_growth_mm": self.hold_growth_mm, "fallback": self.fallback,
            "min_markers": self.min_markers, "max_reproj_px": self.max_reproj_px, "cover": self.cover,
            "fill": list(self.fill), "image_keys": self.image_keys, "mask_suffix": self.mask_suffix,
        }
