"""Pre/post-processor pipelines of `blindfolded_bc` (saved with every checkpoint, reloaded by lerobot-eval).

LeRobot's canonical steps, by their registered names: `rename_observations_processor`, `to_batch_processor`,
`device_processor`, `normalizer_processor` | `unnormalizer_processor`, `device_processor`. lerobot-eval and
lerobot-train (`--policy.path`, resume) override steps by these names, so the pipelines must contain them.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from lerobot_blindfold.policies.blindfolded_bc.configuration_blindfolded_bc import BlindfoldedBCConfig


def make_blindfolded_bc_pre_post_processors(
    config: BlindfoldedBCConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> add batch dim -> device -> normalise (frames and state MEAN_STD, actions IDENTITY by default:
    the config's `normalization_mapping`);
    unnormalise -> cpu. Discrete action indices pass through unchanged (ACTION must stay IDENTITY for them)."""
    return make_default_pre_post_processors(config, dataset_stats)
