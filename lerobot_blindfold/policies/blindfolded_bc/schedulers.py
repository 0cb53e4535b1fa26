"""Step-decay lr schedule (`--scheduler.type=blindfolded_bc_step_decay`): LeRobot has no multi-step decay.

The paper's peg policies halve the lr at fixed iterations; `BlindfoldedBCConfig.lr_decay_steps` selects this
schedule as the policy's training preset.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.optim import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR


@LRSchedulerConfig.register_subclass("blindfolded_bc_step_decay")
@dataclass
class StepDecaySchedulerConfig(LRSchedulerConfig):
    """lr x `factor` at every step in `milestones` (after optional linear warmup over `num_warmup_steps`)."""

    milestones: list[int] = field(default_factory=list)
    factor: float = 0.5
    num_warmup_steps: int | None = None

    def __post_init__(self) -> None:
        if any(m < 1 for m in self.milestones):
            raise ValueError(f"milestones={self.milestones} must be positive step numbers")
        if not 0.0 < self.factor <= 1.0:
            raise ValueError(f"factor={self.factor} must be in (0, 1]")

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        milestones = sorted(self.milestones)
        factor = self.factor
        warmup = self.num_warmup_steps or 0

        # A closure (not a callable object) keeps the scheduler's state_dict JSON-serialisable for checkpoints.
        def lr_lambda(step: int) -> float:
            scale = factor ** sum(step >= m for m in milestones)
            if step < warmup:
                scale *= (step + 1) / warmup
            return scale

        return LambdaLR(optimizer, lr_lambda, -1)
