"""Blindfolds as LeRobot processor steps (registered, serialisable, composable in a pipeline).

They transform the *operator's* observation: the frames a human or a scripted expert is shown. The recorder
and the robot wrapper keep a separate, unmasked copy for the dataset, so no step here can touch recorded data.
Images are HxWx3 uint8 NumPy arrays (the operator's views); ``image_keys=None`` means every such array.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry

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

    radius: float = 1 / 8
    """Disc radius as a fraction of the frame's shorter side; the authors' GUI uses 1/8 (maze), 1/6 (heist)."""
    center_key: str = "agent_center"
    """Observation key holding the agent's (row, col) as fractions of height and width."""
    image_keys: list[str] | None = None
    """Frames to mask; None masks every HxWx3 uint8 array in the observation."""

    def __post_init__(self) -> None:
        if not 0 < self.radius:
            raise ValueError(f"local_view radius={self.radius!r} must be > 0 (a fraction of the frame width)")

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
