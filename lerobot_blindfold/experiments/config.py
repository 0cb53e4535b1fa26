"""The experiment's settings (``--<field>=...``; the game's as LeRobot's ``--env.type=... --env.<field>=...``, the
policy's as ``--policy.<field>=...``); its named presets are in ``presets.py``.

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

from lerobot_blindfold.envs.configs import env_class, facts_of, game_envs
from lerobot_blindfold.envs.facts import GameFacts
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experiments.arms import ArmConfig, parse_arm
from lerobot_blindfold.experiments.launch import LAUNCHERS, RayConfig
from lerobot_blindfold.experiments.pretrain import EncoderPretrainConfig
from lerobot_blindfold.experts.config import PLAYERS, ExpertConfig, ScriptedExpertConfig
from lerobot_blindfold.policies.blindfolded_bc.configuration_blindfolded_bc import BlindfoldedBCConfig


@dataclass
class ExperimentConfig:
    preset: str = "maze-quick"
    """Named settings to start from (``presets.PRESETS``); any other flag overrides them."""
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
    expert_player: str = "optimal"
    """How every arm's scripted expert plays, unless the arm says (its ``player``): "optimal" (the shortest path;
    the blindfolded one the nearest frontier) or "humanlike" (Boltzmann-rational, calibrated to the paper's
    people's steps per demonstration: ``--expert.player`` of ``lerobot-blindfold-record``)."""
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
    checkpoints, or has reached the score's ceiling (10, or 100 percent); its later checkpoints are never trained and
    its worker moves on to the runs still learning. Read from the training suite only. None: every run trains to
    the end."""
    baselines: list[str] | None = None
    """Untrained arms evaluated on the same suites, levels and episodes: "random" (uniform over the env's actions)
    and "random-moves" (uniform over the expert's moves); None: every one that fits the game (its facts)."""
    eval_loop: str = "compact"
    """"compact" (LeRobot's episodes, without policy compute on finished envs) or "lerobot" (its eval_policy_all)."""
    batch_size: int = 16
    """Training windows per batch."""
    lr_schedule: str = "constant"
    """"constant": `--policy.optimizer_lr` throughout (or its `--policy.lr_decay_steps`); "cosine": annealed by a
    cosine to zero over each run's own steps (the arms' step counts differ; `--policy.lr_cosine_steps`)."""
    pretrain: EncoderPretrainConfig = field(default_factory=EncoderPretrainConfig)
    """``--pretrain.enabled=true``: learn the image encoder once from exploration frames of the training suite
    (peg), then train every run on it frozen, its features cached (``pretrain.py``); ``--pretrain.<field>``."""
    policy: BlindfoldedBCConfig = field(default_factory=lambda: BlindfoldedBCConfig(device="cpu", push_to_hub=False))
    """The policy every arm trains: any field of ``blindfolded_bc`` as ``--policy.<field>=...`` (e.g.
    ``--policy.history=8 --policy.hidden_dim=128 --policy.optimizer_lr=1e-3``); lerobot-train gets each field set
    differently from the policy's defaults. ``--policy.device`` (default: the first of cuda, mps, xpu, cpu this
    machine has, LeRobot's order) also runs the evaluation."""
    eval_episodes: int = 50
    """Episodes per suite and checkpoint, each its own level; for peg, per shape (the paper: 24)."""
    eval_batch_size: int = 50
    """Envs stepped together during evaluation."""
    eval_seed: int = 1000
    """lerobot-eval's start seed: episode k plays level lo + (eval_seed + k) mod (hi - lo) of the suite."""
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
    forecast: bool = True
    """Before the first job, measure this machine for a few seconds and print how long the experiment should
    take (``forecast.py``); the progress bar then shows the time remaining. false: neither (a job-count bar)."""

    def __post_init__(self) -> None:
        # The env config checked its own fields when draccus built it; here only that it is a game.
        if facts_of(self.env.type) is None:
            raise ValueError(f"--env.type={self.env.type!r} is not a game the experiment can run; choose one of "
                             f"{game_env_types()}")
        facts = self.facts
        self.arm_specs = [parse_arm(a, facts) if isinstance(a, str) else a for a in self.arms]
        experts = ExpertConfig.get_known_choices()
        if self.expert_player not in PLAYERS:
            raise ValueError(f"--expert_player={self.expert_player!r} is not valid; choose one of {list(PLAYERS)}")
        for arm in self.arm_specs:
            if arm.expert not in experts:
                raise ValueError(f"arm {arm.name!r}: expert {arm.expert!r} is not valid; choose one of {sorted(experts)}")
            if arm.player is not None and arm.player not in PLAYERS:
                raise ValueError(f"arm {arm.name!r}: player {arm.player!r} is not valid; choose one of {list(PLAYERS)}")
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
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule={self.lr_schedule!r} is not valid; choose one of {list(LR_SCHEDULES)}")
        if self.lr_schedule == "cosine" and self.policy.lr_cosine_steps is not None:
            raise ValueError(f"--policy.lr_cosine_steps={self.policy.lr_cosine_steps} and --lr_schedule=cosine both "
                             "set the anneal; give one (--lr_schedule=cosine anneals over each run's steps)")
        if self.pretrain.enabled:
            if not facts.pretrain_frames:
                raise ValueError(f"--pretrain.enabled=true needs a game with an explorer for its frames; "
                                 f"--env.type={self.env.type} has none (blindfold_peg has)")
            if self.policy.image_encoder not in ("auto", "resnet10") or self.policy.resnet_pretrained_path:
                raise ValueError(f"--pretrain.enabled=true trains the ResNet-10 encoder the runs use; drop "
                                 f"--policy.image_encoder={self.policy.image_encoder!r} / "
                                 f"--policy.resnet_pretrained_path={self.policy.resnet_pretrained_path!r}")
            self.policy.image_encoder, self.policy.freeze_image_encoder = "resnet10", True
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

    def expert_for(self, arm: ArmConfig) -> ExpertConfig:
        """The expert config an arm records with: its type, and for a scripted one how it plays."""
        cls = ExpertConfig.get_choice_class(arm.expert)
        if issubclass(cls, ScriptedExpertConfig):
            return cls(player=arm.player or self.expert_player)
        return cls()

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
    return cls(**{f.name: env[f.name] for f in fields(cls)
                  if f.init and f.name in env and f.name not in DERIVED_ENV_FIELDS})


# An env config's fields that follow from its others (peg's features from image_size and obs_type): not saved.
DERIVED_ENV_FIELDS = ("features", "features_map")

# The env settings of experiment configs written before the env was nested (its field -> the env config's field).
LEGACY_ENV_FIELDS = {"distribution_mode": "distribution_mode", "train_levels": "train_levels",
                     "unseen_levels": "unseen_levels", "train_shapes": "train_shapes",
                     "unseen_shapes": "unseen_shapes", "image_size": "image_size", "peg_max_steps": "max_steps"}


def upgrade_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """A saved experiment config in today's form: one written before the env was nested (``game`` and the
    mirrored fields above) gets the ``env`` those stood for, with every other env field at its default as it
    was then; one written before ``expert_player`` existed recorded with the optimal experts; one written before
    a policy field, ``lr_schedule`` or ``pretrain`` existed has them at their defaults (the behaviour before them); so old
    experiment folders resume (``resume.check_resume``) and report (``env_from_config``)."""
    if "expert_player" not in config:  # written before the experts had a human-like player: optimal ones
        arms = [a if not isinstance(a, Mapping) or "player" in a else {**a, "player": None}
                for a in config.get("arms", [])]
        config = {**config, "expert_player": "optimal", **({"arms": arms} if "arms" in config else {})}
    if "lr_schedule" not in config:  # written before the cosine schedule: a constant lr
        config = {**config, "lr_schedule": "constant"}
    if "pretrain" not in config:  # written before encoder pretraining: none
        config = {**config, "pretrain": draccus.encode(EncoderPretrainConfig())}
    policy = config.get("policy")
    if isinstance(policy, Mapping):  # a policy field added since is at its default: what the code did before it
        defaults = draccus.encode(BlindfoldedBCConfig(device=policy.get("device", "cpu")))
        missing = {k: v for k, v in defaults.items() if k not in policy}
        if missing:
            config = {**config, "policy": {**policy, **missing}}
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
    return {"type": env.type, **{k: v for k, v in draccus.encode(env).items() if k not in DERIVED_ENV_FIELDS}}


def encode_config(cfg: ExperimentConfig) -> dict[str, Any]:
    """An experiment config as plain JSON (``config.json``, the resume check, ``results.json``)."""
    return {**draccus.encode(cfg), "env": encode_env(cfg.env)}


def game_env_types() -> list[str]:
    """The ``--env.type`` names of the registered env configs the experiment can run."""
    return sorted(EnvConfig.get_choice_name(cls) for cls in game_envs().values())


def epochs_to_steps(epochs: float, samples: int, batch_size: int) -> int:
    """Optimiser steps for `epochs` passes over `samples` batch rows per epoch (`samples_per_epoch`)."""
    return max(1, math.ceil(epochs * samples / batch_size))


def dataset_frames(dataset: Path) -> int:
    """Frames in a recorded LeRobotDataset (its ``meta/info.json``)."""
    return json.loads((dataset / "meta" / "info.json").read_text())["total_frames"]


def samples_per_epoch(dataset: Path, policy: BlindfoldedBCConfig) -> int:
    """Batch rows in one pass over a dataset: one window per frame (LeRobot's sampler), or, for
    ``train_memory="episode"``, one chunk per `history` frames of each episode (``episode_sampler``)."""
    if policy.train_memory != "episode":
        return dataset_frames(dataset)
    import pyarrow.parquet as pq

    from lerobot_blindfold.policies.blindfolded_bc.episode_sampler import chunks_per_episode

    lengths = [n for f in sorted((dataset / "meta" / "episodes").glob("*/*.parquet"))
               for n in pq.read_table(f, columns=["length"]).column("length").to_pylist()]
    return int(chunks_per_episode(lengths, policy.history).sum())


BASELINES = ("random", "random-moves")
EVAL_LOOPS = ("compact", "lerobot")
LR_SCHEDULES = ("constant", "cosine")
TRAIN_LAUNCHERS = ("lerobot", "accelerate")
