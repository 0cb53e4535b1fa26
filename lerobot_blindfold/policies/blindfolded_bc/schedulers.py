"""The policy's lr schedule (`--scheduler.type=blindfolded_bc_step_decay`): step decays and a cosine anneal.

The paper's peg policies halve the lr at fixed iterations (`BlindfoldedBCConfig.lr_decay_steps`; LeRobot has no
multi-step decay). The CPU maze presets anneal it by a cosine to zero over a run's steps
(`BlindfoldedBCConfig.lr_cosine_steps`): LeRobot's cosine schedules take their length from lerobot-train's
`--steps`, which the experiment sets to each checkpoint interval when it trains a run piecewise, so the length is
the policy's own field here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lerobot.optim import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR


@LRSchedulerConfig.register_subclass("blindfolded_bc_step_decay")
@dataclass
class StepDecaySchedulerConfig(LRSchedulerConfig):
    """lr x `factor` at every step in `milestones` (after optional linear warmup over `num_warmup_steps`), and,
    with `cosine_steps`, x (1 + cos(pi * step / cosine_steps)) / 2: from the full lr to zero at `cosine_steps`."""

    milestones: list[int] = field(default_factory=list)
    factor: float = 0.5
    num_warmup_steps: int | None = None
    cosine_steps: int | None = None

    def __post_init__(self) -> None:
        if any(m < 1 for m in self.milestones):
            raise ValueError(f"milestones={self.milestones} must be positive step numbers")
        if not 0.0 < self.factor <= 1.0:
            raise ValueError(f"factor={self.factor} must be in (0, 1]")
        if self.cosine_steps is not None and self.cosine_steps < 1:
            raise ValueError(f"cosine_steps={self.cosine_steps} must be a positive step count or None")

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        milestones = sorted(self.milestones)
        factor = self.factor
        warmup = self.num_warmup_steps or 0
        cosine = self.cosine_steps

        # A closure (not a callable object) keeps the scheduler's state_dict JSON-serialisable for checkpoints.
        def lr_lambda(step: int) -> float:
            scale = factor ** sum(step >= m for m in milestones)
            if step < warmup:
                scale *= (step + 1) / warmup
            if cosine is not None:
                scale *= 0.5 * (1.0 + math.cos(math.pi * min(step, cosine) / cosine))
            return scale

        return LambdaLR(optimizer, lr_lambda, -1)
