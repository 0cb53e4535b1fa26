"""The flags a draccus config takes, read from the config itself, for short command-line errors and help.

LeRobot's parser (draccus, over argparse) answers a misspelt flag or a ``.type`` it does not know with its whole
usage, every field of every registered choice (100-160 lines), before the one line that says what was wrong.
``check_flags`` looks at the command line first, against the flags of the config *as it is chosen* (the fields
of the ``--env.type``, ``--expert.type`` ... given, or of the field's default), and refuses a wrong one in one line
with the closest valid names (``difflib``) and a pointer to ``--help``; draccus then parses a command line whose
names are all right. ``Flag.summary`` is a field's help (its docstring, as draccus reads it) in one line.
"""

from __future__ import annotations

import dataclasses
import difflib
import re
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

TYPE_KEY = "type"  # draccus's CHOICE_TYPE_KEY: --env.type=...
ALWAYS_VALID = ("help", "h", "config_path")  # draccus's --config_path, and the help flags


class FlagError(ValueError):
    """A flag or a ``.type`` value the config does not take; the message is the one line to print."""


@dataclass
class Flag:
    """One ``--name`` of a config."""

    name: str
    """The dotted name (``env.train_levels``)."""
    default: Any = None
    """Its value when the flag is not given (for a ``.type``: the chosen type's name)."""
    doc: str = ""
    """Its help: the field's docstring or comment."""
    choices: list[str] = field(default_factory=list)
    """For a ``.type``: the registered names it takes."""
    nested: bool = False
    """A nested config (``--env``: draccus takes a config file or mapping for the whole of it)."""

    @property
    def summary(self) -> str:
        """The help's first sentence, on one line."""
        text = " ".join(self.doc.split())
        end = re.search(r"\.\s+(?=[A-Z])", text)  # not at "e.g. cuda"
        return text if end is None else text[: end.start() + 1]


def split_args(args: Sequence[str]) -> list[tuple[str, str | None]]:
    """``(name, value)`` of each flag, as argparse reads them (``--name=value`` or ``--name value``); a token that
    is no flag's value comes as ``("", token)``."""
    out: list[tuple[str, str | None]] = []
    i = 0
    while i < len(args):
        token = args[i]
        if token.startswith("-"):
            name, eq, value = token.lstrip("-").partition("=")
            if not eq and i + 1 < len(args) and not args[i + 1].startswith("-"):
                i += 1
                value = args[i]
            out.append((name, value if (eq or value) else None))
        else:
            out.append(("", token))
        i += 1
    return out


def config_flags(cls: type, args: Sequence[str] = (), prefix: str = "", default: Any = None) -> dict[str, Flag]:
    """Every flag of the dataclass ``cls`` by dotted name, nested configs as draccus nests them; a choice field
    (a draccus ``ChoiceRegistry``: ``env``, ``policy``, ``expert``) gets ``.type`` and the fields of the type
    ``args`` choose (their last ``--x.type=``), else of its default's type."""
    flags: dict[str, Flag] = {}
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001  (an annotation that does not resolve: read the field's own type)
        hints = {}
    chosen = dict(split_args(args))
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        name = f"{prefix}{f.name}"
        value = getattr(default, f.name) if default is not None and hasattr(default, f.name) else _default(f)
        nested = _nested_class(hints.get(f.name, f.type))
        doc = _doc(cls, f.name)
        if nested is None:
            flags[name] = Flag(name, value, doc)
            continue
        flags[name] = Flag(name, value, doc, nested=True)
        if hasattr(nested, "get_known_choices"):  # a draccus choice: --name.type picks the class
            known = nested.get_known_choices()
            current = _choice_name(nested, value)
            picked = chosen.get(f"{name}.{TYPE_KEY}") or current
            flags[f"{name}.{TYPE_KEY}"] = Flag(f"{name}.{TYPE_KEY}", picked, doc, choices=sorted(known))
            if picked not in known:
                continue
            nested = nested.get_choice_class(picked)
            value = value if type(value) is nested else None
        flags.update(config_flags(nested, args, f"{name}.", value))
    return flags


def check_flags(cls: type, args: Sequence[str], prog: str, help_for: Callable[[str], str] | None = None,
                chosen_by: Sequence[str] | None = None, choices: dict[str, list[str]] | None = None) -> None:
    """Raise ``FlagError`` for the first flag of ``args`` that ``cls`` does not take, or a ``.type`` value it
    does not know: one line with the closest name and ``help_for(name)`` (default: ``PROG --help``). The types
    are chosen by ``chosen_by`` (default ``args``; a preset's flags and the user's); ``choices`` narrows the names a
    ``.type`` is shown to take (``{"env.type": [the games]}``) when its value is not a registered name at all."""
    flags = config_flags(cls, args if chosen_by is None else chosen_by)
    hint = help_for or (lambda name: f"{prog} --help lists them")
    for name, value in split_args(args):
        if not name:
            raise FlagError(f"unexpected argument {value!r}: {prog} takes --name=value flags only ({hint('')})")
        if name in ALWAYS_VALID or name.endswith(".discover_packages_path"):  # LeRobot's plugin loading
            continue
        flag = flags.get(name)
        if flag is None:
            names = [n for n, f in flags.items() if not f.nested]
            raise FlagError(f"--{name} is not a flag of {prog}{_scope(name, flags)}"
                            f"{_did_you_mean(name, names, '; did you mean --')} ({hint(name)})")
        if flag.choices and value is not None and value not in flag.choices:  # a registered name the config's
            valid = (choices or {}).get(name, flag.choices)  # own check refuses (aloha, not a game) says why itself
            near = _did_you_mean(value, valid, "; did you mean ")
            raise FlagError(f"--{name}={value} is not valid{near} (choose one of {valid})" if near
                            else f"--{name}={value} is not valid; choose one of {valid}")


def _did_you_mean(word: str, names: list[str], lead: str) -> str:
    """``lead`` + the nearest name + "?" (the nearest whole name, else a name ending in the nearest last part:
    --hidden_dim for --policy.hidden_dim), or "" when none is near."""
    near = difflib.get_close_matches(word, names, n=1, cutoff=0.75)
    last = word.rsplit(".", 1)[-1]
    if not near and "." not in last and last != TYPE_KEY:
        parts = difflib.get_close_matches(last, [n.rsplit(".", 1)[-1] for n in names], n=1, cutoff=0.8)
        near = [n for n in names if parts and n.rsplit(".", 1)[-1] == parts[0]][:1]
    return f"{lead}{near[0]}?" if near else ""


def _scope(name: str, flags: dict[str, Flag]) -> str:
    """" (with --env.type=X)" when ``name`` is under a choice, whose type decides its fields."""
    parts = name.split(".")
    for i in range(len(parts) - 1, 0, -1):
        choice = flags.get(".".join(parts[:i]) + f".{TYPE_KEY}")
        if choice is not None:
            return f" with --{choice.name}={choice.default}"
    return ""


def _nested_class(tp: Any) -> type | None:
    """The dataclass a field holds (through ``X | None``), or None for a plain value (lists and dicts too)."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        tp = members[0] if len(members) == 1 else None
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def _choice_name(registry: Any, value: Any) -> str | None:
    try:
        return registry.get_choice_name(type(value)) if isinstance(value, registry) else None
    except (KeyError, ValueError):  # a default of a class not registered under a name
        return None


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _doc(cls: type, name: str) -> str:
    """A field's help as draccus shows it, from the first class of the MRO that documents it."""
    from draccus.wrappers import docstring

    for klass in cls.__mro__:
        if name not in getattr(klass, "__dataclass_fields__", {}):
            continue
        try:
            text = docstring.get_preferred_help_text(docstring.get_attribute_docstring(klass, name))
        except Exception:  # noqa: BLE001  (draccus reads the source; a class without one has no help)
            text = None
        if text:
            return text
    return ""


def parse_error_line(err: BaseException, hint: str = "") -> str:
    """The one line for an error draccus raised decoding a command line: a config's own check as it says it
    (``lerobot_patches.plugin_errors`` hands it up as a DecodingError with its message), draccus's own as
    ``--field: what went wrong`` + ``hint`` (``--steps: Couldn't parse 'abc' into an int (... --help ...)``)."""
    text = str(err).strip()
    first = text.splitlines()[0] if text else type(err).__name__
    tagged = re.match(r"`([^`]+)`: (.*)", first)
    if not tagged:
        return first
    detail = tagged[2]
    cause = err.__cause__
    if detail.startswith("Failed when parsing") and cause is not None and str(cause).strip():
        detail = str(cause).strip().splitlines()[0]  # draccus's long "Failed when parsing value=..." wraps this
    return f"--{tagged[1]}: {detail}{hint}"
