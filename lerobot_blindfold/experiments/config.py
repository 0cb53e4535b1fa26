"""The experiment's settings (``--<field>=...``; the game's as LeRobot's ``--env.type=... --env.<field>=...``, the
policy's as ``--policy.<field>=...``) and its named presets (``--preset=NAME``).

An experiment compares *arms*: demonstration datasets recorded by one expert under one blindfold, each
cloned by ``blindfolded_bc`` with identical training settings on several seeds, and evaluated on training
and unseen levels. An arm is an ``ArmConfig`` (``arms.py``), any expert behind any registered blindfold (a
user's too):

    --arms='[informed, {name: cone35, expert: informed, blindfold: {type: cone, half_angle_deg: 35}}]'

and the usual ones have short forms, read against the game's own blindfold (its env config's ``facts``):

- ``informed``: the informed expert, no blindfold (the paper's pi_BC);
- ``blindfolded``: the blindfolded expert behind the game's blindfold (maze, heist: the local view; peg: the
  hole mask, so it must find the hole's yaw by feel) (pi_BF-BC);
- ``blindfolded@0.1``: the same with the blindfold's ``radius`` set to 0.1 (the local view's disc, a fraction of
  the frame width);
- ``noise@P``: the same with the blindfold's ``max_noise`` set to P (peg's noise study: the hole mask plus
  per-pixel noise U[0, P]; our scripted operator locates the hole from the painted disc, so it needs the mask
  under the noise; the paper's P = 0 row, an unmasked operator, is the ``informed`` arm);
- ``informed-ext``: the informed expert with as many demonstrations as give the blindfolded arm's total steps
  (the paper's pi_BC-ext).

A short form stays a string in ``config.json``, so an experiment folder written before arms were configs resumes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import draccus
from lerobot.envs.configs import EnvConfig

from lerobot_blindfold.envs.configs import env_class, game_envs
from lerobot_blindfold.envs.facts import GameFacts
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experiments.arms import ArmConfig, parse_arm
from lerobot_blindfold.experiments.launch import LAUNCHERS, RayConfig
from lerobot_blindfold.experts.config import ExpertConfig
from lerobot_blindfold.policies.blindfolded_bc.configuration_blindfolded_bc import BlindfoldedBCConfig


@dataclass
class ExperimentConfig:
    preset: str = "maze-quick"
    """Named settings to start from (see PRESETS); any other flag overrides them."""
    output_dir: str | None = None
    """Where everything goes (default outputs/experiments/<preset>); re-running resumes from it."""
    env: EnvConfig = field(default_factory=lambda: BlindfoldMazeEnv(train_levels="0:100", unseen_levels="1000:max"))
    """The game, as LeRobot's ``--env.type=...`` with its fields as ``--env.<field>=...`` (e.g. ``--env.type=
    blindfold_maze --env.train_levels=0:100 --env.unseen_levels=1000:max``; ``blindfold_peg``'s
    ``--env.train_shapes``, ``--env.image_size``, ``--env.max_steps``): any registered env config with ``facts``,
    a user's too. Experts demonstrate on its training suite and every arm is evaluated on both its suites."""
    arms: list[ArmConfig | str] = field(default_factory=lambda: ["informed", "blindfolded"])
    """Demonstration conditions to compare: short forms or ``{name: ..., expert: ..., blindfold: {type: ...}}``
    mappings (see the module docstring)."""
    episodes_per_level: int = 4
    """Demonstrations per training level and arm (the paper: 20); for peg, per training shape (the paper: 400)."""
    video: bool = False
    """Store recorded frames as (lossy) video instead of PNG images (peg at the paper's scale: several GB of PNG)."""
    keep_failed: bool = False
    """Keep demonstrations that time out (the paper keeps successes only)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """Training seeds per arm (the paper: 10)."""
    steps: int = 600
    """Optimiser steps per training run (unless `epochs` is set)."""
    epochs: float | None = None
    """Train for this many passes over each arm's dataset instead of `steps` (the paper counts epochs): steps =
    ceil(epochs x frames / batch_size), one training window ending at each frame per epoch."""
    eval_points: int = 3
    """Checkpoints evaluated per run, evenly spaced, the last one at the final step. The reported ("selected")
    checkpoint of each run is its best on the training suite (the paper's early stopping), never chosen by the
    unseen suite."""
    stop_patience: int | None = None
    """Stop a run early once its training-suite score has not beaten its best for this many consecutive
    checkpoints, or has reached the score's ceiling (10 / 100%); its later checkpoints are never trained and its
    worker moves on to the runs still learning. Read from the training suite only. None: every run trains to
    the end."""
    baselines: list[str] | None = None
    """Untrained arms evaluated on the same suites, levels and episodes: "random" (uniform over the env's actions)
    and "random-moves" (uniform over the expert's moves); None: every one that fits the game (its facts)."""
    eval_loop: str = "compact"
    """"compact" (LeRobot's episodes, without policy compute on finished envs) or "lerobot" (its eval_policy_all)."""
    batch_size: int = 16
    """Training windows per batch."""
    policy: BlindfoldedBCConfig = field(default_factory=lambda: BlindfoldedBCConfig(device="cpu", push_to_hub=False))
    """The policy every arm trains: any field of ``blindfolded_bc`` as ``--policy.<field>=...`` (e.g.
    ``--policy.history=8 --policy.hidden_dim=128 --policy.optimizer_lr=1e-3``); lerobot-train gets each field set
    differently from the policy's defaults. ``--policy.device`` (default cpu) also runs the evaluation."""
    eval_episodes: int = 50
    """Episodes per suite and checkpoint, each its own level; for peg, per shape (the paper: 24)."""
    eval_batch_size: int = 50
    """Envs stepped together during evaluation."""
    eval_seed: int = 1000
    """lerobot-eval's start seed: episode k plays level lo + (eval_seed + k) % (hi - lo) of the suite."""
    num_workers: int = 0
    """DataLoader workers of lerobot-train."""
    parallel: int = 2
    """Training/evaluation workers side by side, one core each (the local launcher; a local Ray's CPUs)."""
    train_launcher: str = "lerobot"
    """"lerobot" (one lerobot-train process per run) or "accelerate" (``accelerate launch --num_processes=
    processes_per_run lerobot-train``: one run data-parallel over several processes or GPUs)."""
    processes_per_run: int = 1
    """Processes of one run under --train_launcher=accelerate; each gets batch_size / processes_per_run windows, so
    the global batch stays batch_size."""
    launcher: str = "local"
    """"local" (a thread per worker on this machine) or "ray" (Ray tasks, on this machine or a cluster)."""
    ray: RayConfig = field(default_factory=RayConfig)
    """--launcher=ray settings (address, resources per job, retries)."""

    def __post_init__(self) -> None:
        # The env config checked its own fields when draccus built it; here only that it is a game.
        if not isinstance(getattr(self.env, "facts", None), GameFacts):
            raise ValueError(f"--env.type={self.env.type!r} is not a game the experiment can run; choose one of "
                             f"{game_env_types()}")
        facts = self.facts
        self.arm_specs = [parse_arm(a, facts) if isinstance(a, str) else a for a in self.arms]
        experts = ExpertConfig.get_known_choices()
        for arm in self.arm_specs:
            if arm.expert not in experts:
                raise ValueError(f"arm {arm.name!r}: expert {arm.expert!r} is not valid; choose one of {sorted(experts)}")
            try:
                arm.blindfold_for(facts).steps(facts.name)  # a blindfold that does not fit the game: refused now
            except ValueError as err:
                raise ValueError(f"arm {arm.name!r}: {err}") from None
        if len({a.name for a in self.arm_specs}) != len(self.arm_specs):
            raise ValueError(f"arms {self.arms} repeat a name")
        if any(a.extended for a in self.arm_specs) and not any(a.name == "blindfolded" for a in self.arm_specs):
            raise ValueError("arm 'informed-ext' matches the 'blindfolded' arm's steps; add 'blindfolded' to --arms")
        for name in ("episodes_per_level", "steps", "eval_points", "batch_size", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)} must be >= 1")
        if self.stop_patience is not None and self.stop_patience < 1:
            raise ValueError(f"stop_patience={self.stop_patience} must be >= 1 (or unset, to train every run to the end)")
        if self.epochs is not None and not self.epochs > 0:
            raise ValueError(f"epochs={self.epochs} must be > 0 (or unset, to train for `steps`)")
        if self.baselines is None:
            self.baselines = list(facts.baselines)
        for name in self.baselines:
            if name not in BASELINES:
                raise ValueError(f"baseline {name!r} is not valid; choose from {list(BASELINES)}")
            if name not in facts.baselines:
                raise ValueError(f"baseline {name!r} does not fit {facts.name}; choose from {list(facts.baselines)}")
        if self.eval_loop not in EVAL_LOOPS:
            raise ValueError(f"eval_loop={self.eval_loop!r} is not valid; choose one of {list(EVAL_LOOPS)}")
        if self.parallel < 1:
            raise ValueError(f"parallel={self.parallel} must be >= 1")
        if self.train_launcher not in TRAIN_LAUNCHERS:
            raise ValueError(f"train_launcher={self.train_launcher!r} is not valid; "
                             f"choose one of {list(TRAIN_LAUNCHERS)}")
        if self.processes_per_run < 1 or self.batch_size % self.processes_per_run:
            raise ValueError(f"processes_per_run={self.processes_per_run} must be >= 1 and divide batch_size="
                             f"{self.batch_size} (each process takes an equal share of the global batch)")
        if self.processes_per_run > 1 and self.train_launcher != "accelerate":
            raise ValueError(f"processes_per_run={self.processes_per_run} needs --train_launcher=accelerate")
        if self.launcher not in LAUNCHERS:
            raise ValueError(f"launcher={self.launcher!r} is not valid; choose one of {list(LAUNCHERS)}")
        if not self.seeds:
            raise ValueError("seeds must list at least one training seed")

    @property
    def facts(self) -> GameFacts:
        """What the experiment knows about its game: its env config's ``facts``."""
        return self.env.facts

    @property
    def suites(self) -> tuple[str, str]:
        """The evaluation suites' names: training and unseen levels (maze, heist) or shapes (peg)."""
        return self.facts.suites


def env_from_config(config: Mapping[str, Any]) -> EnvConfig:
    """The env config of a saved experiment config (``config.json``, ``results.json``'s ``config``)."""
    env = dict(upgrade_config(config)["env"])
    cls = EnvConfig.get_choice_class(env.pop("type"))
    derived = ("features", "features_map")  # follow from the other fields (peg's from image_size and obs_type)
    return cls(**{f.name: env[f.name] for f in fields(cls) if f.init and f.name in env and f.name not in derived})


# The env settings of experiment configs written before the env was nested (its field -> the env config's field).
LEGACY_ENV_FIELDS = {"distribution_mode": "distribution_mode", "train_levels": "train_levels",
                     "unseen_levels": "unseen_levels", "train_shapes": "train_shapes",
                     "unseen_shapes": "unseen_shapes", "image_size": "image_size", "peg_max_steps": "max_steps"}


def upgrade_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """A saved experiment config in today's form: one written before the env was nested (``game`` and the
    mirrored fields above) gets the ``env`` those stood for, with every other env field at its default as it
    was then, so old experiment folders resume and report (``resume.check_resume``, ``Results.from_json``)."""
    if "game" not in config:
        return dict(config)
    cls = env_class(config["game"])
    names = {f.name for f in fields(cls)}
    env = cls(**{theirs: config[ours] for ours, theirs in LEGACY_ENV_FIELDS.items()
                 if theirs in names and ours in config})
    new = {k: v for k, v in config.items() if k != "game" and k not in LEGACY_ENV_FIELDS}
    return {**new, "env": encode_env(env)}


def encode_env(env: EnvConfig) -> dict[str, Any]:
    """An env config as plain JSON: its type and settings (its features follow from them)."""
    derived = ("features", "features_map")
    return {"type": env.type, **{k: v for k, v in draccus.encode(env).items() if k not in derived}}


def encode_config(cfg: ExperimentConfig) -> dict[str, Any]:
    """An experiment config as plain JSON (``config.json``, the resume check, ``results.json``)."""
    return {**draccus.encode(cfg), "env": encode_env(cfg.env)}


def game_env_types() -> list[str]:
    """The ``--env.type`` names of the registered env configs the experiment can run."""
    return sorted(EnvConfig.get_choice_name(cls) for cls in game_envs().values())


def epochs_to_steps(epochs: float, samples: int, batch_size: int) -> int:
    """Optimiser steps for `epochs` passes over `samples` batch rows per epoch (`samples_per_epoch`)."""
    return max(1, math.ceil(epochs * samples / batch_size))


def samples_per_epoch(dataset: Path, policy: BlindfoldedBCConfig) -> int:
    """Batch rows in one pass over a dataset: one window per frame (LeRobot's sampler), or, for
    ``train_memory="episode"``, one chunk per `history` frames of each episode (``episode_sampler``)."""
    if policy.train_memory != "episode":
        return json.loads((dataset / "meta" / "info.json").read_text())["total_frames"]
    import pyarrow.parquet as pq

    from lerobot_blindfold.policies.blindfolded_bc.episode_sampler import chunks_per_episode

    lengths = [n for f in sorted((dataset / "meta" / "episodes").glob("*/*.parquet"))
               for n in pq.read_table(f, columns=["length"]).column("length").to_pylist()]
    return int(chunks_per_episode(lengths, policy.history).sum())


BASELINES = ("random", "random-moves")
EVAL_LOOPS = ("compact", "lerobot")
TRAIN_LAUNCHERS = ("lerobot", "accelerate")


def _peg_split(k: int) -> list[str]:
    """peg-k<k>: train on the first k of the paper's five training shapes, test on the other shapes."""
    from lerobot_blindfold.peg.shapes import TRAIN_SHAPES

    return [f"--env.train_shapes={','.join(TRAIN_SHAPES[:k])}", "--env.unseen_shapes=rest"]


# Maze on levels 0:100, tested on levels from 1000 on: the CPU presets' split.
MAZE_100 = ["--env.type=blindfold_maze", "--env.train_levels=0:100", "--env.unseen_levels=1000:max"]

# The network and learning rate of the 2-CPU-core procgen presets: a small IMPALA on frames average-pooled to
# 32 px (3x faster steps; maze's walls, mouse and cheese and heist's keys and locks stay visible), LayerNorm
# before a GRU of 256 (without it the blindfolded clone's loss sat at its action prior, ln 4, for 2200 steps;
# with it the prior is left by ~600), 8-step windows (as fast as episode chunks and not worse: README).
CPU_POLICY = ["--policy.history=8", "--policy.hidden_dim=256", "--policy.impala_channels=[8,16,16]",
              "--policy.optimizer_lr=1e-3", "--policy.feature_norm=true", "--policy.image_downsample=2",
              "--policy.train_memory=window"]
# The earlier CPU network (GRU of 128 on full 64 px frames, no LayerNorm): peg-cpu and sweep-radius were measured
# with it (README) and keep it.
SMALL_POLICY = ["--policy.history=8", "--policy.hidden_dim=128", "--policy.impala_channels=[8,16,16]",
                "--policy.optimizer_lr=1e-3"]

# The paper's peg protocol (400 demonstrations per training shape and expert, 24 attempts per shape, a GRU of
# 1024 over a ResNet-10 of both wrist cameras and an MLP of the state, Gaussian head): a GPU job. The paper's
# batch of 1024 is of single transitions; ours are 32-step windows, so 64 of them hold 2048 transitions.
PEG_PAPER = [
    "--env.type=blindfold_peg", "--arms=[informed,blindfolded]", "--episodes_per_level=400", "--seeds=[0,1,2]",
    "--steps=20000", "--eval_points=5", "--batch_size=64", "--policy.history=32", "--policy.hidden_dim=1024",
    "--policy.optimizer_lr=3e-4", "--eval_episodes=24", "--eval_batch_size=24", "--policy.device=cuda",
    "--num_workers=8",
]


# Each preset is the list of flags it stands for; flags given on the command line come after and win.
PRESETS: dict[str, list[str]] = {
    # The README default: 2 CPU cores, <= 15 minutes after the set-up; both clones competent on their training
    # levels. Each arm trains 4 epochs of its own data (informed ~1400 steps, blindfolded ~4300: its
    # demonstrations are 3x longer), so neither is left at its action prior. Two checkpoints (2 and 4 epochs):
    # with 4 every run still selected its last one, and the evaluations cost ~1.5 minutes of the 15.
    "maze-quick": [
        *MAZE_100, "--arms=[informed,blindfolded]",
        "--episodes_per_level=4", "--seeds=[0,1,2]", "--epochs=4", "--eval_points=2", "--batch_size=16",
        *CPU_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
    # maze-quick's data and network with 5 seeds, 6 epochs per arm and 5 checkpoints; a run stops once its
    # training-level score is 10/10 or has not improved for 2 checkpoints. Measured: 21 minutes on 2 cores, both
    # clones competent (informed 9.63, blindfolded 9.40 on training levels; README).
    "maze-cpu": [
        *MAZE_100, "--arms=[informed,blindfolded]",
        "--episodes_per_level=4", "--seeds=[0,1,2,3,4]", "--epochs=6", "--eval_points=5", "--stop_patience=2",
        "--batch_size=16", *CPU_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
    # Heist on 2 CPU cores: 3 demonstrations on each of 100 levels (informed ~32 steps each, blindfolded ~70),
    # 8 epochs per arm, 5 seeds. At 4 epochs the blindfolded clone was not competent (5.9 on 3 seeds; the figure
    # is 6); a probe of 8 epochs on its training levels only (seeds 0, 1: 4.2 / 4.8 at 4 epochs, 5.5 / 6.8 at 6,
    # 6.7 / 7.0 at 8; README) set 8.
    "heist-cpu": [
        "--env.type=blindfold_heist", "--env.train_levels=0:100", "--env.unseen_levels=1000:max",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=3", "--seeds=[0,1,2,3,4]", "--epochs=8", "--eval_points=4", "--batch_size=16",
        *CPU_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
    # A few minutes: the end-to-end test's preset.
    "maze-tiny": [
        "--env.type=blindfold_maze", "--env.train_levels=0:12", "--env.unseen_levels=1000:max",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=2", "--seeds=[0,1]", "--steps=30", "--eval_points=2", "--batch_size=4",
        "--policy.history=4", "--policy.hidden_dim=16", "--policy.impala_channels=[4,8,8]",
        "--policy.optimizer_lr=1e-3", "--eval_episodes=6", "--eval_batch_size=6",
    ],
    # The paper's protocol (200 levels, 20 demonstrations per level, 10 seeds, its hyperparameters, 40 epochs as
    # its Table 8): a GPU job.
    "maze-paper": [
        "--env.type=blindfold_maze", "--env.train_levels=0:200", "--env.unseen_levels=250:max",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=20", "--seeds=[0,1,2,3,4,5,6,7,8,9]", "--epochs=40", "--eval_points=10",
        "--batch_size=256", "--policy.history=32", "--policy.hidden_dim=1024", "--policy.optimizer_lr=1e-5",
        "--eval_episodes=100", "--policy.device=cuda", "--num_workers=8",
    ],
    "heist-paper": [
        "--env.type=blindfold_heist", "--env.train_levels=0:200", "--env.unseen_levels=250:max",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=20", "--seeds=[0,1,2,3,4,5,6,7,8,9]", "--epochs=40", "--eval_points=10",
        "--batch_size=128", "--policy.history=32", "--policy.hidden_dim=1024", "--policy.optimizer_lr=1e-5",
        "--eval_episodes=100", "--policy.device=cuda", "--num_workers=8",
    ],
    # 100 levels with the BC-ext arm (paper Table 8).
    "maze-100": [
        "--env.type=blindfold_maze", "--env.train_levels=0:100", "--env.unseen_levels=250:max",
        "--arms=[informed,informed-ext,blindfolded]", "--episodes_per_level=20", "--seeds=[0,1,2,3,4]",
        "--epochs=40", "--eval_points=8", "--batch_size=256", "--policy.history=32", "--policy.hidden_dim=1024",
        "--policy.optimizer_lr=1e-5", "--eval_episodes=100", "--policy.device=cuda", "--num_workers=8",
    ],
    # Peg: train on k shapes, test on the rest (paper Figs. 6 and 8).
    **{f"peg-k{k}": [*PEG_PAPER, *_peg_split(k)] for k in (2, 3, 4, 5)},
    # Peg noise study (paper Table 2): train square, star; test plus, ellipse; 400 demonstrations per P level.
    "peg-noise": [
        *PEG_PAPER, "--env.train_shapes=square,star", "--env.unseen_shapes=plus,ellipse",
        "--arms=[informed,noise@100,noise@170,noise@200]", "--episodes_per_level=200",
    ],
    # Peg on 2 CPU cores: train hexagon and star (peg-k2's split), the paper's 400 demonstrations per shape, SERL's
    # short episodes (150 steps: the experts need 20-90), 64 px cameras pooled to 32 px into an IMPALA trained end
    # to end (no ImageNet trunk offline; a frozen random ResNet-10 never inserted the star), the mixture head (the
    # yaw command is bimodal), lr halved at 3k and 4.5k steps (constant lr left checkpoints swinging 6% -> 59% ->
    # 6% on the training shapes), 16 attempts per shape and checkpoint. Chosen on training-shape probes (README).
    "peg-cpu": [
        "--env.type=blindfold_peg", *_peg_split(2), "--env.image_size=64", "--env.max_steps=150",
        "--arms=[informed,blindfolded]",
        "--episodes_per_level=400", "--seeds=[0,1,2,3,4]", "--steps=6000", "--eval_points=3", "--batch_size=16",
        *SMALL_POLICY, "--policy.action_head=gmm", "--policy.image_downsample=2",
        "--policy.lr_decay_steps=[3000,4500]", "--eval_episodes=16", "--eval_batch_size=32",
    ],
    # A few minutes on a CPU: the peg end-to-end test's preset (small images, short episodes, few steps).
    "peg-tiny": [
        "--env.type=blindfold_peg", "--env.train_shapes=square", "--env.unseen_shapes=circle",
        "--env.image_size=64",
        "--policy.image_encoder=resnet10", "--policy.freeze_image_encoder=true", "--policy.action_head=gmm",
        "--arms=[informed,blindfolded]", "--episodes_per_level=2", "--seeds=[0]",
        "--steps=6", "--eval_points=1", "--batch_size=2", "--policy.history=4", "--policy.hidden_dim=16",
        "--policy.optimizer_lr=1e-3", "--eval_episodes=2", "--eval_batch_size=2",
    ],
    # Beyond the paper: blindfold strength from none (a disc wider than the frame) to very small, with
    # maze-quick's settings per arm (about 45 minutes on 2 CPU cores).
    "sweep-radius": [
        *MAZE_100,
        "--arms=[informed,blindfolded@1.5,blindfolded@0.35,blindfolded@0.25,blindfolded@0.125,blindfolded@0.08]",
        "--episodes_per_level=4", "--seeds=[0,1,2]", "--steps=300", "--eval_points=2", "--batch_size=16",
        *SMALL_POLICY, "--eval_episodes=60", "--eval_batch_size=60",
    ],
}
