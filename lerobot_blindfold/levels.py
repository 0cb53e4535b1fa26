"""Level ranges ("0:200", "250:max") and the train/unseen split check shared by envs, recorder and experiments."""

from __future__ import annotations

import re
from dataclasses import dataclass

from lerobot_blindfold.procgen.core import MAX_LEVEL


_YAML_INT = "tag:yaml.org,2002:int"
# YAML 1.1's int pattern without its base-60 branch ("10:20" would otherwise be read as 620).
_INT_NO_SEXAGESIMAL = re.compile(
    r"^(?:[-+]?0b[0-1_]+|[-+]?0[0-7_]+|[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+)$"
)


def keep_level_ranges_literal() -> None:
    """Make LeRobot's CLI (draccus, which reads every value as YAML) keep ``--env.train_levels=10:20`` a string.

    YAML 1.1 resolves ``a:b`` with ``b < 60`` as a base-60 integer; no LeRobot option is written that way, so
    dropping that branch of the int resolver only stops level ranges from being silently rewritten.
    """
    try:
        from draccus.parsers import yaml_loader
    except ImportError:
        return
    for loader in (yaml_loader.SafeLoaderWithInclusion, yaml_loader.FullLoaderWithInclusion):
        resolvers = {}
        for first, entries in loader.yaml_implicit_resolvers.items():
            kept = [(tag, rx) for tag, rx in entries if tag != _YAML_INT]
            if len(kept) != len(entries):
                kept.append((_YAML_INT, _INT_NO_SEXAGESIMAL))
            resolvers[first] = kept
        loader.yaml_implicit_resolvers = resolvers


@dataclass(frozen=True)
class LevelRange:
    """Level seeds ``[start, stop)``."""

    start: int
    stop: int

    @classmethod
    def parse(cls, text: str) -> LevelRange:
        """``"lo:hi"`` (hi exclusive); ``"lo:max"`` or ``"lo:"`` run up to Procgen's largest level seed.

        On LeRobot's command line write ``lo:max``: draccus reads values as YAML, where ``250:`` is a mapping.
        """
        if str(text).startswith("{") and str(text).endswith(": None}"):
            raise ValueError(f"level range {text!r} looks like YAML's reading of 'lo:'; write 'lo:max' instead")
        lo_s, sep, hi_s = str(text).partition(":")
        if not sep:
            raise ValueError(f"level range {text!r} has no ':'; write 'lo:hi' (hi exclusive) or 'lo:max'")
        try:
            lo = int(lo_s)
            hi = int(hi_s) if hi_s.strip() not in ("", "max") else MAX_LEVEL
        except ValueError:
            raise ValueError(f"level range {text!r} is not valid; write 'lo:hi' or 'lo:max' with integers") from None
        if lo < 0 or hi <= lo or hi > MAX_LEVEL:
            raise ValueError(f"level range {text!r} is empty or out of [0, {MAX_LEVEL}); write 'lo:hi' with 0 <= lo < hi")
        return cls(lo, hi)

    @property
    def num_levels(self) -> int:
        return self.stop - self.start

    def __len__(self) -> int:
        return self.num_levels

    def __iter__(self):
        return iter(range(self.start, self.stop))

    def __contains__(self, level: object) -> bool:
        return isinstance(level, int) and self.start <= level < self.stop

    def overlaps(self, other: LevelRange) -> bool:
        return self.start < other.stop and other.start < self.stop

    def __str__(self) -> str:
        return f"{self.start}:{'max' if self.stop == MAX_LEVEL else self.stop}"


def check_disjoint(train: LevelRange, unseen: LevelRange) -> None:
    """Training and unseen levels must never overlap: evaluation on 'unseen' levels would be a lie."""
    if train.overlaps(unseen):
        raise ValueError(
            f"train levels {train} and unseen levels {unseen} overlap; choose disjoint ranges "
            f"(e.g. train 0:200, unseen 250:max)"
        )


keep_level_ranges_literal()
