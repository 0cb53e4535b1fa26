"""Check the package's layering: no import circle, no import of a higher layer, pure simulators, game names
only where games live.

    python -m lerobot_blindfold.tools.check_layers      # prints the violations; exit 1 if any

The rule (``docs/architecture.md``): the game packages ``procgen/`` and ``peg/`` are the simulators and hold
nothing else; every layer above them has one module per game where it needs game-specific code
(``experts/maze.py``, ``experts/peg.py``, ``record/procgen_source.py``, ``record/peg_source.py``). A module may
import its own package and any lower layer, never a higher one (lazy imports inside functions count too).
Simulator modules import neither torch, LeRobot nor draccus. Circles are reported between packages and between
modules, for every import: module-level ones, lazy ones inside functions (a circle that only works because one side
waits) and ``if TYPE_CHECKING:`` ones: a type
that two modules need of each other belongs in a third (or is a Protocol), not in a circle hidden from the
interpreter. A game's name (the ``facts.name`` of a registered env config) as a string literal (``"maze"``) may
appear only in the simulators, the experts and the env configs (which state each game's facts, ``envs/facts.py``);
anywhere else it is a place a new game would have to be added by hand.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

PACKAGE = "lerobot_blindfold"
LAYERS: list[tuple[str, tuple[str, ...]]] = [  # lowest first
    ("simulators", ("procgen", "peg")),
    ("shared", ("__init__", "registration", "levels", "ui", "lerobot_patches", "cli", "folders", "interrupts",
                "pictures")),
    ("LeRobot glue", ("blindfolds", "envs", "policies")),
    ("experts", ("experts",)),
    ("recording", ("record",)),
    ("lerobot-record plugins", ("teleop", "robots")),
    ("analysis and drivers", ("metrics", "experiments", "demo", "tools", "serve")),
]
FORBIDDEN_IN_SIMULATORS = ("torch", "lerobot", "draccus", "torchvision")
GAME_NAME_HOMES = ("procgen", "peg", "experts", "envs")  # units that may name a game
LAYER_OF = {unit: i for i, (_, units) in enumerate(LAYERS) for unit in units}


def _modules(root: Path) -> dict[str, Path]:
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def unit_of(module: str) -> str:
    """The layer unit of a module: its sub-package or top-level module (``__init__`` for the package itself)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(module: str, path: Path) -> list[tuple[str, int]]:
    """(imported module, line) for every import in ``path``: at module level, under ``if TYPE_CHECKING:`` (it never
    runs, but it is the same dependency for the reader and the type checker) or inside a function."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((target, node.lineno))
            if target.startswith(PACKAGE):  # `from pkg import x`: x may be a module
                found += [(f"{target}.{a.name}", node.lineno) for a in node.names]
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def game_names() -> set[str]:
    """The games there are: the names in the facts of every registered env config (``envs.configs.game_envs``),
    so a new game is checked without being added here."""
    from lerobot_blindfold.envs.configs import game_envs

    return set(game_envs())


def game_name_literals(root: Path | None = None) -> list[str]:
    """``path:line: 'maze'`` for every game name written as a string literal outside ``GAME_NAME_HOMES`` (this
    checker excepted). Docstrings and longer strings do not count: only a literal that *is* a game's name."""
    root = root or Path(__file__).resolve().parents[1]
    names = game_names()
    found = []
    for module, path in _modules(root).items():
        if unit_of(module) in GAME_NAME_HOMES or module == f"{PACKAGE}.tools.check_layers":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names:
                found.append(f"{path.relative_to(root.parent)}:{node.lineno}: {node.value!r}")
    return found


def check(root: Path | None = None) -> list[str]:
    """Every violation as one line (empty: the layering holds)."""
    root = root or Path(__file__).resolve().parents[1]
    modules = _modules(root)
    problems: list[str] = []
    unit_graph: dict[str, set[str]] = defaultdict(set)
    module_graph: dict[str, set[str]] = defaultdict(set)
    for module, path in modules.items():
        unit = unit_of(module)
        if unit not in LAYER_OF:
            problems.append(f"{module}: '{unit}' is in no layer of tools/check_layers.LAYERS")
            continue
        for target, line in _imports(module, path):
            where = f"{path.relative_to(root.parent)}:{line}"
            top = target.split(".")[0]
            if top != PACKAGE:
                if LAYER_OF[unit] == 0 and top in FORBIDDEN_IN_SIMULATORS:
                    problems.append(f"{where}: simulator module {module} imports {target}")
                continue
            other = unit_of(target)
            while target not in modules and target.count(".") > 1:  # `from pkg.mod import name`
                target = target.rsplit(".", 1)[0]
            if other != unit:
                unit_graph[unit].add(other)
                if LAYER_OF.get(other, -1) > LAYER_OF[unit]:
                    problems.append(f"{where}: {module} ({LAYERS[LAYER_OF[unit]][0]}) imports {target} "
                                    f"({LAYERS[LAYER_OF[other]][0]}), a higher layer")
            if target != module and target in modules and not modules[target].name == "__init__.py":
                module_graph[module].add(target)
    problems += [f"import circle between packages: {' <-> '.join(c)}" for c in _cycles(unit_graph)]
    problems += [f"import circle between modules: {' <-> '.join(c)}" for c in _cycles(module_graph)]
    problems += [f"{where} names a game outside the simulators, experts and env configs"
                 for where in game_name_literals(root)]
    return problems


def main() -> None:
    problems = check()
    for line in problems:
        print(line)
    print(f"{len(problems)} layering problem(s)" if problems else "layers hold: no circle, no upward import, "
          "pure simulators, no game name outside the games")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
