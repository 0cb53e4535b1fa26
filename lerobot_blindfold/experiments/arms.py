"""An experiment's arm: one expert behind one blindfold (``ArmConfig``), and the short forms that stand for the
usual ones (``informed``, ``blindfolded``, ``blindfolded@0.1``, ``noise@P``, ``informed-ext``; see
``experiments/config.py``). A short form is read against the game's own blindfold (its env config's
``facts.blindfold``): ``blindfolded@R`` sets its ``radius``, ``noise@P`` its ``max_noise``, and the blindfold's
own ``__post_init__`` checks the value, the one place it is checked.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import draccus
from draccus.parsers.decoding import decode_dataclass

from lerobot_blindfold.blindfolds.config import BlindfoldConfig, NoBlindfoldConfig
from lerobot_blindfold.envs.facts import GameFacts
from lerobot_blindfold.lerobot_patches import config_error


@dataclass
class ArmConfig:
    """One demonstration condition: an expert behind a blindfold."""

    name: str
    """The arm's name in the results; its dataset's and runs' folder name (``@`` replaced)."""
    expert: str = "blindfolded"
    """The demonstrator, any ``--expert.type`` (``informed``, ``blindfolded``, ...)."""
    blindfold: BlindfoldConfig | None = None
    """What the expert is shown, any registered ``--blindfold.type`` with its fields; None: nothing hidden for
    the informed expert, the game's own blindfold (``facts.blindfold`` of its env config) for any other."""
    extended: bool = False
    """Record as many demonstrations as give the ``blindfolded`` arm's total steps (informed-ext)."""
    player: str | None = None
    """How a scripted expert plays (``--expert.player``): "optimal" or "humanlike"; None: the experiment's
    ``--expert_player``."""

    @property
    def radius(self) -> float | None:
        """The blindfold's radius, if it has one and the arm set it (the report's blindfold-strength sweep)."""
        return getattr(self.blindfold, "radius", None)

    @property
    def noise(self) -> int | None:
        """The blindfold's noise, if it has one and the arm set it (the report's noise sweep)."""
        return getattr(self.blindfold, "max_noise", None)

    def blindfold_for(self, facts: GameFacts) -> BlindfoldConfig:
        """What the arm's expert is shown in the game of ``facts``; what its blindfold leaves to the game (a local
        view's radius) comes from the game's own (``BlindfoldConfig.completed``)."""
        if self.blindfold is not None:
            return self.blindfold.completed(facts.blindfold)
        return NoBlindfoldConfig() if self.expert == "informed" else replace(facts.blindfold)


# The short forms' "@" settings: which field of the game's blindfold each sets, and how its value is read.
SUGAR: dict[str, tuple[str, type]] = {"blindfolded": ("radius", float), "noise": ("max_noise", int)}
SUGAR_HINT = {"radius": "blindfolded@<radius>", "max_noise": "noise@<P>"}


def short_forms(facts: GameFacts) -> list[str]:
    """The short arm forms that fit the game of ``facts``."""
    names = {f.name for f in fields(facts.blindfold)}
    return ["informed", "informed-ext", "blindfolded", *(SUGAR_HINT[f] for f, _ in SUGAR.values() if f in names)]


def parse_arm(text: str, facts: GameFacts) -> ArmConfig:
    """A short form as the ``ArmConfig`` it stands for in the game of ``facts`` (see the module docstring)."""
    if text in ("informed", "informed-ext"):
        return ArmConfig(text, "informed", NoBlindfoldConfig(), extended=text == "informed-ext")
    if text == "blindfolded":
        return ArmConfig(text, "blindfolded")
    kind, at, value = text.partition("@")
    if not at or kind not in SUGAR:
        raise ValueError(f"unknown arm {text!r}; valid for {facts.name}: {', '.join(short_forms(facts))}, or "
                         "{name: NAME, expert: TYPE, blindfold: {type: TYPE, ...}}")
    name, cast = SUGAR[kind]
    default = facts.blindfold
    if name not in {f.name for f in fields(default)}:
        raise ValueError(f"arm {text!r} sets the {name} of {facts.name}'s blindfold ({default.type}), which has "
                         f"none; valid for {facts.name}: {', '.join(short_forms(facts))}")
    try:
        number = cast(value)
    except ValueError:
        raise ValueError(f"arm {text!r}: {value!r} after '@' is not {'a number' if cast is float else 'an integer'}"
                         f" (e.g. {SUGAR_HINT[name]})") from None
    try:
        blindfold = replace(default, **{name: number})  # the blindfold's own check of the value
    except ValueError as err:
        raise ValueError(f"arm {text!r}: {err}") from None
    return ArmConfig(text, "blindfolded", blindfold)


def _decode_arm(raw: Any, path: tuple[str, ...] = ()) -> ArmConfig | str:
    """An arm as written: a short form stays a string (read against the game later), a mapping is an
    ``ArmConfig`` (draccus would otherwise turn a mapping it cannot read into a string, hiding the error)."""
    if isinstance(raw, str):
        return raw
    if not isinstance(raw, Mapping):
        raise ValueError(f"arm {raw!r} is neither a short form nor a mapping {{name: ..., blindfold: ...}}")
    btype = (raw.get("blindfold") or {}).get("type") if isinstance(raw.get("blindfold"), Mapping) else None
    if btype is not None and btype not in BlindfoldConfig.get_known_choices():
        raise ValueError(f"arm {raw.get('name')!r}: blindfold type {btype!r} is not valid; choose one of "
                         f"{sorted(BlindfoldConfig.get_known_choices())} (register yours before parsing)")
    try:
        return decode_dataclass(ArmConfig, dict(raw), path)
    except Exception as err:  # noqa: BLE001  (draccus wraps the blindfold's own ValueError)
        raise ValueError(f"arm {raw.get('name')!r}: {config_error(err)}") from None


draccus.decode.register(ArmConfig | str, _decode_arm)
