"""Blindfolds: masks on what the operator sees (never on what is recorded)."""

from .config import BlindfoldConfig, HoleMaskConfig, LocalViewConfig, NoBlindfoldConfig, NoiseConfig
from .masks import add_noise, disc_mask, fill_mask, local_view
from .steps import HoleMaskBlindfold, LocalViewBlindfold, NoBlindfold, NoiseBlindfold

__all__ = [
    "BlindfoldConfig", "HoleMaskBlindfold", "HoleMaskConfig", "LocalViewBlindfold", "LocalViewConfig",
    "NoBlindfold", "NoBlindfoldConfig", "NoiseBlindfold", "NoiseConfig", "add_noise", "disc_mask", "fill_mask",
    "local_view",
]
