"""Level ranges ("0:200", "250:") and the train/unseen split check shared by envs, recorder and experiments."""

from __future__ import annotations

from dataclasses import dataclass

MAX_LEVEL = 2**31 - 1  # Procgen's level seeds live in [0, 2^31 - 1)


@dataclass(frozen=True)
class LevelRange:
    """Level seeds ``[start, stop)``."""

    start: int
    stop: int

    @classmethod
    def parse(cls, text: str) -> LevelRange:
        """``"lo:hi"`` (hi exclusive), ``"lo:"`` (up to Procgen's maximum) or a single level ``"lo"``."""
        lo_s, sep, hi_s = str(text).partition(":")
        try:
            lo = int(lo_s)
            hi = (int(hi_s) if hi_s.strip() else MAX_LEVEL) if sep else lo + 1
        except ValueError:
            raise ValueError(f"level range {text!r} is not valid; write 'lo:hi', 'lo:' or 'lo' with integers") from None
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
        return f"{self.start}:{self.stop}"


def check_disjoint(train: LevelRange, unseen: LevelRange) -> None:
    """Training and unseen levels must never overlap: evaluation on 'unseen' levels would be a lie."""
    if train.overlaps(unseen):
        raise ValueError(
            f"train levels {train} and unseen levels {unseen} overlap; choose disjoint ranges "
            f"(e.g. train 0:200, unseen 250:)"
        )
