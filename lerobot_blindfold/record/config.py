"""What a recording is: ``lerobot-blindfold-record``'s config (``RecordConfig``, ``--dataset.*``) and the
description of a dataset it writes to ``meta/blindfold.json``, which a resume must match field by field."""

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from lerobot.envs.configs import EnvConfig

from lerobot_blindfold.blindfolds.config import BlindfoldConfig, NoBlindfoldConfig
from lerobot_blindfold.envs.configs import game_blindfold  # importing it registers the --env.type choices
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.config import ExpertConfig, InformedExpertConfig

from .sources import Source


@dataclass
class RecordDatasetConfig:
    repo_id: str = "local/blindfold_demos"
    """Dataset id (any 'owner/name'; nothing is pushed)."""
    root: str | None = None
    """Directory of the dataset on local disk (required)."""
    episodes_per_level: int = 1
    """Demonstrations per level (per shape for peg). The paper: 20."""
    video: bool = False
    """Store frames as (lossy) video instead of lossless PNG images."""
    flush_every: int = 50
    """Episodes journaled between two appends to the dataset (each append ends with a finalize)."""
    writer: str = "fast"
    """"fast": the project's format-exact v3 writer (images only); "lerobot": LeRobot's own (always for video)."""


@dataclass
class RecordConfig:
    env: EnvConfig = field(default_factory=BlindfoldMazeEnv)
    expert: ExpertConfig = field(default_factory=InformedExpertConfig)
    blindfold: BlindfoldConfig = field(default_factory=NoBlindfoldConfig)
    dataset: RecordDatasetConfig = field(default_factory=RecordDatasetConfig)
    keep_failed: bool = True
    """Keep episodes that end without success (timeouts); the paper keeps successes only."""
    resume: bool = False
    """Continue an existing dataset at --dataset.root (after a crash or to add episodes)."""
    seed: int = 0
    """Base seed: each planned episode's expert and noise seeds derive from it and the level."""
    max_steps: int | None = None
    """Stop an episode after this many actions (None: the env's own timeout). The authors' GUI: 500."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        if self.dataset.root is None:
            raise ValueError("--dataset.root is required (the local directory to write the dataset to)")
        if self.dataset.writer not in ("fast", "lerobot"):
            raise ValueError(f"--dataset.writer={self.dataset.writer!r} is not valid; choose one of ['fast', 'lerobot']")
        if self.dataset.episodes_per_level < 1:
            raise ValueError(f"--dataset.episodes_per_level={self.dataset.episodes_per_level} must be >= 1")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"--max_steps={self.max_steps} must be >= 1")


def describe(cfg: RecordConfig, source: Source) -> dict[str, Any]:
    """Everything that shapes an episode or its storage; a resume must match it field by field."""
    return {
        "env": source.describe(),
        "expert": {"type": cfg.expert.type, **asdict(cfg.expert)},
        "blindfold": {"type": cfg.blindfold.type, **asdict(cfg.blindfold)},
        "keep_failed": cfg.keep_failed,
        "seed": cfg.seed,
        "max_steps": cfg.max_steps,
        "video": cfg.dataset.video,
    }


def as_applied(description: dict[str, Any], game: str) -> dict[str, Any]:
    """``description`` with its blindfold as the recording applies it in ``game`` (``envs.configs.game_blindfold``),
    for a resume to compare: a local view written without a radius (the game's own) and one with the game's radius
    written out record the same frames, so either resumes the other; likewise an expert written before it had a
    ``player`` and the optimal player. (An experiment's blindfolded arm wrote None
    before the games' radii moved into their facts, and writes the radius since.) A blindfold this version cannot
    build is compared as written."""
    return {**description, "expert": _expert_as_applied(description.get("expert")),
            "blindfold": _blindfold_as_applied(description.get("blindfold"), game)}


def _blindfold_as_applied(spec: Any, game: str) -> Any:
    try:
        kind = BlindfoldConfig.get_choice_class(spec["type"])
        blindfold = game_blindfold(kind(**{k: v for k, v in spec.items() if k != "type"}), game)
    except (KeyError, TypeError, ValueError):
        return spec
    return {"type": blindfold.type, **asdict(blindfold)}


def _expert_as_applied(spec: Any) -> Any:
    """An expert with every field this version has: one recorded before a field existed (``player``, ``beta``
    before the human-like players) recorded as that field's default (the optimal player)."""
    try:
        expert = ExpertConfig.get_choice_class(spec["type"])(**{k: v for k, v in spec.items() if k != "type"})
    except (KeyError, TypeError, ValueError):
        return spec
    return {"type": expert.type, **asdict(expert)}


def first_difference(ours: Any, theirs: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """The first field (dotted path) where two descriptions differ, with both values. A ``type`` is compared
    before its settings: another --blindfold.type is that, not a difference in a field the types do not share."""
    if isinstance(ours, dict) and isinstance(theirs, dict):
        for key in sorted(set(ours) | set(theirs), key=lambda k: (k != "type", str(k))):
            found = first_difference(ours.get(key, "<missing>"), theirs.get(key, "<missing>"), f"{path}.{key}")
            if found:
                return found
        return None
    return None if ours == theirs else (path.lstrip("."), ours, theirs)


def non_finite(tree: Any, path: str = "") -> tuple[str, float] | None:
    """The first field holding inf or nan (meta/blindfold.json is JSON, which has neither), with its value."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            found = non_finite(value, f"{path}.{key}")
            if found:
                return found
    elif isinstance(tree, float) and not math.isfinite(tree):
        return path.lstrip("."), tree
    return None
