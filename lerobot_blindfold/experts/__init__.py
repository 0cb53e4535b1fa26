"""Demonstrators: scripted (informed, blindfolded) and human experts behind one interface."""

from .base import Expert, RandomExpert
from .config import BlindfoldedExpertConfig, ExpertConfig, HumanExpertConfig, InformedExpertConfig, RandomExpertConfig

__all__ = [
    "BlindfoldedExpertConfig", "Expert", "ExpertConfig", "HumanExpertConfig", "InformedExpertConfig",
    "RandomExpert", "RandomExpertConfig",
]
