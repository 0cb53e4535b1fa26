"""Level ranges ("0:200", "250:max") and the train/unseen split check shared by envs, recorder and experiments."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot_blindfold.procgen.core import MAX_LEVEL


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

