"""LeRobot policy `blindfolded_bc`: recurrent BC (encoder -> GRU -> head) of "Blindfolded Experts Generalize Better".

Importing this package registers the config (`--policy.type=blindfolded_bc`), its lr schedule and its training
sampler for `train_memory="episode"` (`lerobot_patches.register_sampler`), and exposes the modeling and processor
modules LeRobot resolves by naming convention.
"""

from lerobot_blindfold import lerobot_patches
from lerobot_blindfold.policies.blindfolded_bc.configuration_blindfolded_bc import BlindfoldedBCConfig
from lerobot_blindfold.policies.blindfolded_bc.episode_sampler import make_sampler
from lerobot_blindfold.policies.blindfolded_bc.modeling_blindfolded_bc import BlindfoldedBCPolicy
from lerobot_blindfold.policies.blindfolded_bc.processor_blindfolded_bc import (
    make_blindfolded_bc_pre_post_processors,
)
from lerobot_blindfold.policies.blindfolded_bc.schedulers import StepDecaySchedulerConfig

lerobot_patches.register_sampler("blindfolded_bc", make_sampler)

__all__ = [
    "BlindfoldedBCConfig",
    "BlindfoldedBCPolicy",
    "StepDecaySchedulerConfig",
    "make_blindfolded_bc_pre_post_processors",
]
