"""The experiment's settings (``--<field>=...``) and its named presets (``--preset=NAME``).

An experiment compares *arms*: demonstration datasets recorded by one expert under one blindfold, each
cloned by ``blindfolded_bc`` with identical training settings on several seeds, and evaluated on training
and unseen levels. Arms are written as strings:

- ``informed``: the informed expert, no blindfold (the paper's pi_BC);
- ``blindfolded``: the blindfolded expert behind the local-view blindfold (pi_BF-BC);
- ``blindfolded@0.1``: the same with the disc radius 0.1 of the frame width;
- ``informed-ext``: the informed expert with as many demonstrations as give the blindfolded arm's total steps
  (the paper's pi_BC-ext).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot_blindfold.levels import LevelRange, check_disjoint


@dataclass(frozen=True)
class Arm:
    """One demonstration condition."""

    name: str
    expert: str  # "informed" | "blindfolded"
    radius: float | None = None  # local-view radius (fraction of the width); None: the game's default
    extended: bool = False  # informed-ext: match the blindfolded arm's total steps

    @classmethod
    def parse(cls, text: str) -> Arm:
        if text == "informed":
            return cls(text, "informed")
        if text == "informed-ext":
            return cls(text, "informed", extended=True)
        if text == "blindfolded":
            return cls(text, "blindfolded")
        if text.startswith("blindfolded@"):
            try:
                radius = float(text.split("@", 1)[1])
            except ValueError:
                radius = -1.0
            if radius <= 0:
                raise ValueError(f"arm {text!r}: the radius after '@' must be a positive number (e.g. blindfolded@0.1)")
            return cls(text, "blindfolded", radius=radius)
        raise ValueError(
            f"unknown arm {text!r}; valid: informed, informed-ext, blindfolded, blindfolded@<radius>"
        )


@dataclass
class ExperimentConfig:
    preset: str = "maze-quick"
    """Named settings to start from (see PRESETS); any other flag overrides them."""
    output_dir: str | None = None
    """Where everything goes (default outputs/experiments/<preset>); re-running resumes from it."""
    game: str = "maze"
    """'maze' or 'heist'."""
    distribution_mode: str = "easy"
    """Procgen difficulty."""
    train_levels: str = "0:100"
    """Levels the experts demonstrate and the policies train on ('lo:hi')."""
    unseen_levels: str = "1000:max"
    """Levels for the unseen-levels suite ('lo:hi' or 'lo:'); never overlapping the training levels."""
    arms: list[str] = field(default_factory=lambda: ["informed", "blindfolded"])
    """Demonstration conditions to compare (see the module docstring)."""
    episodes_per_level: int = 4
    """Demonstrations per training level and arm (the paper: 20)."""
    keep_failed: bool = False
    """Keep demonstrations that time out (the paper keeps successes only)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """Training seeds per arm (the paper: 10)."""
    steps: int = 600
    """Optimiser steps per training run."""
    eval_points: int = 3
    """Checkpoints evaluated per run, evenly spaced, the last one at `steps`."""
    batch_size: int = 16
    """Training windows per batch."""
    history: int = 16
    """Window length (GRU unroll) in steps."""
    hidden_dim: int = 128
    """GRU hidden size (the paper: 1024 maze)."""
    impala_channels: list[int] = field(default_factory=lambda: [16, 32, 32])
    """IMPALA stage channels (the paper: 16, 32, 32)."""
    lr: float = 5e-4
    """Adam learning rate (the paper: 1e-5 with far more steps)."""
    rollout_memory: str = "episode"
    """'episode' carries the GRU state through an episode; 'window' re-runs the last `history` steps."""
    eval_episodes: int = 50
    """Episodes per suite and checkpoint (each its own level)."""
    eval_batch_size: int = 50
    """Envs stepped together during evaluation."""
    eval_seed: int = 1000
    """lerobot-eval's start seed: episode k plays level lo + (eval_seed + k) % (hi - lo) of the suite."""
    num_workers: int = 0
    """DataLoader workers of lerobot-train."""
    device: str = "cpu"
    """Torch device for training and evaluation."""
    parallel: int = 2
    """Training/evaluation workers side by side, one core each."""

    def __post_init__(self) -> None:
        if self.game not in ("maze", "heist"):
            raise ValueError(f"game={self.game!r} is not valid; choose one of ['maze', 'heist']")
        check_disjoint(LevelRange.parse(self.train_levels), LevelRange.parse(self.unseen_levels))
        self.arm_specs = [Arm.parse(a) for a in self.arms]
        if len({a.name for a in self.arm_specs}) != len(self.arm_specs):
            raise ValueError(f"arms {self.arms} repeat a name")
        if any(a.extended for a in self.arm_specs) and not any(a.name == "blindfolded" for a in self.arm_specs):
            raise ValueError("arm 'informed-ext' matches the 'blindfolded' arm's steps; add 'blindfolded' to --arms")
        for name in ("episodes_per_level", "steps", "eval_points", "batch_size", "history", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)} must be >= 1")
        if self.parallel < 1:
            raise ValueError(f"parallel={self.parallel} must be >= 1")
        if not self.seeds:
            raise ValueError("seeds must list at least one training seed")


# Each preset is the list of flags it stands for; flags given on the command line come after and win.
PRESETS: dict[str, list[str]] = {
    # The README default: 2 CPU cores, <= 20 minutes after the set-up.
    "maze-quick": [
        "--game=maze", "--train_levels=0:100", "--unseen_levels=1000:max", "--arms=[informed,blindfolded]",
        "--episodes_per_level=4", "--seeds=[0,1,2]", "--steps=300", "--eval_points=2", "--batch_size=16",
        "--history=8", "--hidden_dim=128", "--impala_channels=[16,32,32]", "--lr=1e-3", "--eval_episodes=40",
        "--eval_batch_size=40",
    ],
    # A few minutes: the end-to-end test's preset.
    "maze-tiny": [
        "--game=maze", "--train_levels=0:12", "--unseen_levels=1000:max", "--arms=[informed,blindfolded]",
        "--episodes_per_level=2", "--seeds=[0,1]", "--steps=30", "--eval_points=2", "--batch_size=4",
        "--history=4", "--hidden_dim=16", "--impala_channels=[4,8,8]", "--lr=1e-3", "--eval_episodes=6",
        "--eval_batch_size=6",
    ],
    # The paper's protocol (200 levels, 20 demonstrations per level, 10 seeds, its hyperparameters): a GPU job.
    "maze-paper": [
        "--game=maze", "--train_levels=0:200", "--unseen_levels=250:max", "--arms=[informed,blindfolded]",
        "--episodes_per_level=20", "--seeds=[0,1,2,3,4,5,6,7,8,9]", "--steps=40000", "--eval_points=10",
        "--batch_size=256", "--history=32", "--hidden_dim=1024", "--lr=1e-5", "--eval_episodes=100",
        "--device=cuda", "--num_workers=8",
    ],
    "heist-paper": [
        "--game=heist", "--train_levels=0:200", "--unseen_levels=250:max", "--arms=[informed,blindfolded]",
        "--episodes_per_level=20", "--seeds=[0,1,2,3,4,5,6,7,8,9]", "--steps=40000", "--eval_points=10",
        "--batch_size=128", "--history=32", "--hidden_dim=1024", "--lr=1e-5", "--eval_episodes=100",
        "--device=cuda", "--num_workers=8",
    ],
    # 100 levels with the BC-ext arm (paper Table 8).
    "maze-100": [
        "--game=maze", "--train_levels=0:100", "--unseen_levels=250:max",
        "--arms=[informed,informed-ext,blindfolded]", "--episodes_per_level=20", "--seeds=[0,1,2,3,4]",
        "--steps=20000", "--eval_points=8", "--batch_size=256", "--history=32", "--hidden_dim=1024",
        "--lr=1e-5", "--eval_episodes=100", "--device=cuda", "--num_workers=8",
    ],
    # Beyond the paper: blindfold strength from none (a disc wider than the frame) to very small.
    "sweep-radius": [
        "--game=maze", "--train_levels=0:100", "--unseen_levels=1000:max",
        "--arms=[informed,blindfolded@1.5,blindfolded@0.35,blindfolded@0.25,blindfolded@0.125,blindfolded@0.08]",
        "--episodes_per_level=4", "--seeds=[0,1,2]", "--steps=600", "--eval_points=3", "--batch_size=16",
        "--history=16", "--hidden_dim=128", "--lr=5e-4", "--eval_episodes=50",
    ],
}
