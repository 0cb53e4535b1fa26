"""The study config: which games and levels, which conditions (blindfolds), how many people, in which order.

A YAML or JSON file (or a preset name, ``demo`` or ``paper``)::

    name: pilot
    participants: 20            # the assignment is planned for this many people
    consent_version: "2026-01"  # recorded with every episode; a participant consents to exactly this version
    order: counterbalanced      # participant k plays the conditions rotated by k (half play masked first)
    levels: disjoint            # nobody plays a level masked after seeing it unmasked (or: masked_first)
    recruitment_link: true      # the shared /join link enrols; false: personal invitations only
    max_steps: 500              # the authors' GUI's step limit
    games:
      - {game: maze, levels: "0:200", repeats: 10}   # 10 demonstrations per level and condition, 20 people
    conditions:
      - {name: masked, blindfold: {type: local_view}}
      - {name: unmasked, blindfold: {type: none}}

Every setting is checked here, before anything is written; errors name the field and the bad value.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from lerobot_blindfold.blindfolds.config import BlindfoldConfig
from lerobot_blindfold.levels import LevelRange
from lerobot_blindfold.procgen.core import DISTRIBUTION_MODES
from lerobot_blindfold.procgen.gym_env import REDUCED_ACTIONS

# The Procgen games, one move per key press; peg (real time, MuJoCo) is not served: its 10 Hz rendering per person
# is unmeasured.
SERVED_GAMES = tuple(REDUCED_ACTIONS)
MAZE, HEIST = SERVED_GAMES
ORDERS = ("counterbalanced", "as_listed")
# How a participant's levels relate across conditions; each keeps a masked level unseen before it is played
# masked (its map is what the blindfold hides). "disjoint": each person plays a level in one condition only
# (needs repeats x conditions <= participants); "masked_first": each person plays their levels in every
# condition, every masked block before any unmasked one (the within-subject design, counterbalanced only
# among the masked conditions and among the unmasked ones).
LEVEL_RULES = ("disjoint", "masked_first")
# Settings added after studies were first served: the value a study.json without them was served with (a
# setting missing there that is not listed here cannot be assumed: such a folder is refused).
BEFORE_SETTING = {"recruitment_link": True}
IMAGE_FORMATS = {"jpeg": ".jpg", "png": ".png", "webp": ".webp"}
NAME = re.compile(r"^[a-z][a-z0-9_]{0,31}$")  # condition and study names become dataset folder names

DEFAULT_INSTRUCTIONS = (
    "You will play short video-game levels, one move per key press. In the maze, find the cheese. In heist, "
    "collect the keys in order, open the locks and take the gem. Some blocks show the whole level; in others you "
    "see only a small disc around your character and have to explore. Each level ends when you reach the goal or "
    "run out of steps. You may close this page at any time and come back with the same link: you continue where "
    "you left off."
)
DEFAULT_CONSENT = (
    "Your key presses, the game frames they produce and the time each step took are recorded for research on "
    "learning from demonstrations, under a pseudonymous participant code. No name, e-mail or other personal data "
    "is collected. Taking part is voluntary and you may stop at any time."
)


def _check_name(what: str, value: Any) -> str:
    if not isinstance(value, str) or not NAME.match(value):
        raise ValueError(f"{what}={value!r} must be lower-case letters, digits and '_' (a folder name), "
                         "starting with a letter, at most 32 characters")
    return value


def _check_int(what: str, value: Any, lo: int, hi: int | None = None) -> None:
    # bool is an int to Python, but `repeats: true` is a typo, not a number
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        raise ValueError(f"{what}={value!r} must be an integer in {lo}..{hi if hi is not None else 'any'}")


def _from_dict(cls: type, data: Any, where: str) -> Any:
    """``cls(**data)``, refusing unknown keys (a typo would otherwise silently use a default)."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a mapping, got {type(data).__name__}: {data!r}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{where} has unknown field(s) {unknown}; known: {sorted(known)}")
    return cls(**data)


@dataclass(frozen=True)
class GameBlock:
    """One game of the study: its levels, and how many different people play each level in each condition."""

    game: str
    levels: str
    repeats: int = 1
    """Demonstrations per level and condition, each from a different participant (needs repeats <= participants)."""
    distribution_mode: str = "easy"
    max_steps: int | None = None
    """Step limit of this game's episodes; None: the study's ``max_steps``."""

    def __post_init__(self) -> None:
        if self.game not in SERVED_GAMES:
            raise ValueError(f"games[].game={self.game!r} cannot be served; choose one of {list(SERVED_GAMES)}")
        if not isinstance(self.levels, str):  # YAML reads an unquoted 10:30 as the sexagesimal number 630
            raise ValueError(f"games[{self.game}].levels={self.levels!r} must be a string 'lo:hi'; quote it in YAML")
        self.level_range  # noqa: B018  (parses, and so checks, the range)
        _check_int(f"games[{self.game}].repeats", self.repeats, 1)
        if self.distribution_mode not in DISTRIBUTION_MODES:
            raise ValueError(f"games[{self.game}].distribution_mode={self.distribution_mode!r} is not valid; choose "
                             f"one of {list(DISTRIBUTION_MODES)}")
        if self.max_steps is not None:
            _check_int(f"games[{self.game}].max_steps", self.max_steps, 1)

    @property
    def level_range(self) -> LevelRange:
        levels = LevelRange.parse(self.levels)
        if levels.num_levels > 100_000:
            raise ValueError(f"games[{self.game}].levels={self.levels!r} has {levels.num_levels} levels; a study "
                             "plays a bounded range")
        return levels


@dataclass(frozen=True)
class Condition:
    """A way of seeing the game: a name (the dataset's folder and the participant's label) and a blindfold."""

    name: str
    blindfold: dict[str, Any] = field(default_factory=lambda: {"type": "none"})
    """A ``--blindfold.*`` config as a mapping: ``{type: local_view, radius: 0.125}``, ``{type: none}``, ..."""
    instructions: str = ""
    """Shown before each block in this condition (default: a sentence that says what is hidden)."""

    def __post_init__(self) -> None:
        _check_name("conditions[].name", self.name)
        if not isinstance(self.blindfold, dict):
            raise ValueError(f"conditions[{self.name}].blindfold={self.blindfold!r} must be a mapping such as "
                             "{type: local_view}")
        self.blindfold_config()  # noqa: B018  (builds, and so checks, the blindfold)

    def blindfold_config(self) -> BlindfoldConfig:
        spec = dict(self.blindfold)
        kind = spec.pop("type", None)
        choices = BlindfoldConfig.get_known_choices()
        if kind not in choices:
            raise ValueError(f"conditions[{self.name}].blindfold.type={kind!r} is not valid; choose one of "
                             f"{sorted(choices)}")
        try:
            return _from_dict(BlindfoldConfig.get_choice_class(kind), spec, f"conditions[{self.name}].blindfold")
        except TypeError as err:
            raise ValueError(f"conditions[{self.name}].blindfold: {err}") from None

    @property
    def masked(self) -> bool:
        return self.blindfold.get("type", "none") != "none"

    def text(self) -> str:
        if self.instructions:
            return self.instructions
        if self.masked:
            return "In this block you see only part of the level around your character: explore to find the goal."
        return "In this block you see the whole level."


@dataclass(frozen=True)
class StudyConfig:
    name: str
    participants: int
    games: tuple[GameBlock, ...]
    conditions: tuple[Condition, ...]
    order: str = "counterbalanced"
    """"counterbalanced": participant k plays the conditions rotated by k (with two, half play the first one
    first); "as_listed": everyone in the listed order."""
    levels: str = "disjoint"
    """Which levels a person plays in which condition (``LEVEL_RULES``): "disjoint" (default: each person plays a
    level in one condition only) or "masked_first" (every condition, masked blocks first). Either way nobody
    plays a level masked after seeing its map unmasked."""
    recruitment_link: bool = True
    """Whether the shared link (``/join/<token>``) enrols; false: only the organiser's personal invitations."""
    consent_version: str = "1"
    consent_text: str = DEFAULT_CONSENT
    instructions: str = DEFAULT_INSTRUCTIONS
    seed: int = 0
    """Shuffles each participant's level order; seeds any noise blindfold per episode."""
    max_steps: int = 500
    keep_failed: bool = True
    """Keep episodes that end at the step limit (a person's study keeps every attempt; filter later)."""
    image_format: str = "jpeg"
    """How frames travel to the browser: "jpeg" (default; smallest to encode), "png", "webp"."""
    image_quality: int = 90
    flush_every: int = 20
    """Journaled episodes per dataset between two appends to the LeRobotDataset (also on shutdown and on the
    organiser's request); finished episodes are safe in the journal in between."""

    def __post_init__(self) -> None:
        _check_name("name", self.name)
        _check_int("participants", self.participants, 1, 10_000)
        if not self.games:
            raise ValueError("games is empty; name at least one game (maze, heist)")
        if not self.conditions:
            raise ValueError("conditions is empty; name at least one (e.g. masked and unmasked)")
        for kind, items in (("games", [g.game for g in self.games]), ("conditions", [c.name for c in self.conditions])):
            dup = sorted({x for x in items if items.count(x) > 1})
            if dup:
                raise ValueError(f"{kind} lists {dup} more than once")
        if self.order not in ORDERS:
            raise ValueError(f"order={self.order!r} is not valid; choose one of {list(ORDERS)}")
        if self.levels not in LEVEL_RULES:
            raise ValueError(f"levels={self.levels!r} is not valid; choose one of {list(LEVEL_RULES)}")
        for block in self.games:
            if block.repeats > self.participants:
                raise ValueError(f"games[{block.game}].repeats={block.repeats} needs as many different people, but "
                                 f"participants={self.participants}")
            people, fits = block.repeats * len(self.conditions), self.participants // len(self.conditions)
            if self.levels == "disjoint" and people > self.participants:
                fix = (f"lower repeats to {fits} or " if fits else "") + "choose levels: masked_first"
                raise ValueError(
                    f"games[{block.game}].repeats={block.repeats} in {len(self.conditions)} conditions needs {people} "
                    f"different people under levels: disjoint (each plays a level in one condition only), but "
                    f"participants={self.participants}; {fix}")
        if not isinstance(self.recruitment_link, bool):
            raise ValueError(f"recruitment_link={self.recruitment_link!r} must be true or false")
        if not isinstance(self.consent_version, str) or not self.consent_version or len(self.consent_version) > 64:
            raise ValueError(f"consent_version={self.consent_version!r} must be a non-empty string of <= 64 chars")
        if self.image_format not in IMAGE_FORMATS:
            raise ValueError(f"image_format={self.image_format!r} is not valid; choose one of {list(IMAGE_FORMATS)}")
        _check_int("image_quality", self.image_quality, 1, 100)
        _check_int("max_steps", self.max_steps, 1)
        _check_int("flush_every", self.flush_every, 1)
        _check_int("seed", self.seed, 0)
        if not isinstance(self.keep_failed, bool):
            raise ValueError(f"keep_failed={self.keep_failed!r} must be true or false")
        for what in ("consent_text", "instructions"):
            if not isinstance(getattr(self, what), str):
                raise ValueError(f"{what}={getattr(self, what)!r} must be a string")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StudyConfig:
        data = dict(data) if isinstance(data, dict) else data
        if not isinstance(data, dict):
            raise ValueError(f"a study config must be a mapping, got {type(data).__name__}")
        lists = {key: data.pop(key, None) or [] for key in ("games", "conditions")}
        for key, items in lists.items():
            if not isinstance(items, (list, tuple)):
                raise ValueError(f"{key} must be a list, got {type(items).__name__}: {items!r}")
        games = tuple(_from_dict(GameBlock, g, f"games[{i}]") for i, g in enumerate(lists["games"]))
        conds = tuple(_from_dict(Condition, c, f"conditions[{i}]") for i, c in enumerate(lists["conditions"]))
        return _from_dict(cls, {**data, "games": games, "conditions": conds}, "study")

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))  # tuples as lists: comparable with a reloaded study.json

    def dataset_keys(self) -> list[str]:
        """One LeRobotDataset per (game, condition), named ``<game>_<condition>``."""
        return [dataset_key(g.game, c.name) for g in self.games for c in self.conditions]

    def block(self, game: str) -> GameBlock:
        return next(b for b in self.games if b.game == game)

    def condition(self, name: str) -> Condition:
        return next(c for c in self.conditions if c.name == name)

    def steps_limit(self, game: str) -> int:
        block = self.block(game)
        return block.max_steps if block.max_steps is not None else self.max_steps


def dataset_key(game: str, condition: str) -> str:
    return f"{game}_{condition}"


PRESETS: dict[str, dict[str, Any]] = {
    # A few minutes per person: try the server, or run a pilot with 4 people.
    "demo": {
        "name": "demo", "participants": 4,
        "games": [{"game": MAZE, "levels": "0:8", "repeats": 2}, {"game": HEIST, "levels": "0:4", "repeats": 2}],
        "conditions": [{"name": "masked", "blindfold": {"type": "local_view"}},
                       {"name": "unmasked", "blindfold": {"type": "none"}}],
    },
    # The paper's: 20 people each play all 200 maze and 200 heist levels, once masked and once unmasked; masked
    # first, so that no level's map is seen before it is played blindfolded.
    "paper": {
        "name": "paper", "participants": 20, "levels": "masked_first",
        "games": [{"game": MAZE, "levels": "0:200", "repeats": 20},
                  {"game": HEIST, "levels": "0:200", "repeats": 20}],
        "conditions": [{"name": "masked", "blindfold": {"type": "local_view"}},
                       {"name": "unmasked", "blindfold": {"type": "none"}}],
    },
}


def load_study(source: str | Path) -> StudyConfig:
    """A preset name (``demo``, ``paper``) or a YAML / JSON file."""
    if str(source) in PRESETS:
        return StudyConfig.from_dict(PRESETS[str(source)])
    path = Path(source)
    if not path.is_file():
        raise ValueError(f"--study={str(source)!r} is neither a preset ({sorted(PRESETS)}) nor a file")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except ValueError as err:  # JSONDecodeError is one
        raise ValueError(f"--study={str(source)!r} is not valid JSON: {err}") from None
    except Exception as err:  # noqa: BLE001  (yaml.YAMLError and its kinds)
        raise ValueError(f"--study={str(source)!r} is not valid YAML: {' '.join(str(err).split())}") from None
    return StudyConfig.from_dict(data)
