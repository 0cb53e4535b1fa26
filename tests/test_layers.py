"""The layering holds: ``tools.check_layers`` passes (and catches circles, upward imports and impure simulators
planted in a copy of the package), and the simulators with the scripted experts really load neither torch,
LeRobot nor draccus (each module imported alone in a fresh interpreter)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_blindfold.tools.check_layers import check, game_name_literals

PKG = Path(__file__).resolve().parents[1] / "lerobot_blindfold"
SIMULATORS = sorted(
    [f"lerobot_blindfold.procgen.{p.stem}" for p in (PKG / "procgen").glob("*.py") if p.stem != "__init__"]
    + [f"lerobot_blindfold.peg.{p.stem}" for p in (PKG / "peg").glob("*.py") if p.stem != "__init__"]
    + ["lerobot_blindfold.blindfolds.masks", "lerobot_blindfold.experts.base", "lerobot_blindfold.experts.maze",
       "lerobot_blindfold.experts.heist", "lerobot_blindfold.experts.peg"]
)
FORBIDDEN = ("torch", "lerobot", "draccus")


def loaded_frameworks(module: str, frameworks: tuple[str, ...] = FORBIDDEN) -> list[str]:
    """The `frameworks` that importing `module` alone, in a fresh interpreter, loads."""
    code = f"import sys, {module}; print(sorted(x for x in {frameworks!r} if x in sys.modules))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return eval(proc.stdout.strip().splitlines()[-1])  # noqa: S307  (a printed list of our own strings)


def test_simulator_modules_import_no_framework() -> None:
    leaks = {m: found for m in SIMULATORS if (found := loaded_frameworks(m))}
    assert not leaks, f"simulator modules importing {FORBIDDEN}: {leaks}"


@pytest.mark.parametrize("module", ["lerobot_blindfold.experiments.peg_experts", "lerobot_blindfold.experts.peg_human"])
def test_game_side_tools_load_no_torch_or_lerobot(module) -> None:
    assert loaded_frameworks(module, ("torch", "lerobot")) == []


def test_the_package_layering_holds() -> None:
    assert check() == []
    assert game_name_literals() == []  # no game named outside the simulators, experts and env configs


def test_check_layers_catches_circles_upward_imports_and_framework_imports(tmp_path: Path) -> None:
    pkg = tmp_path / "lerobot_blindfold"
    shutil.copytree(PKG, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    with open(pkg / "peg" / "shapes.py", "a") as f:
        f.write("\nimport torch\nfrom lerobot_blindfold.record.sources import episode_seed\n")
    with open(pkg / "experts" / "base.py", "a") as f:
        f.write("\nfrom lerobot_blindfold.experts import maze\n")  # maze imports base at module level
    problems = check(pkg)
    assert any("simulator module lerobot_blindfold.peg.shapes imports torch" in p for p in problems), problems
    assert any("peg.shapes (simulators) imports lerobot_blindfold.record.sources (recording), a higher layer" in p
               for p in problems), problems
    assert any(p.startswith("import circle between packages:") and "peg" in p and "record" in p
               for p in problems), problems
    assert any(p == "import circle between modules: lerobot_blindfold.experts.base <-> lerobot_blindfold.experts.maze"
               for p in problems), problems
    proc = subprocess.run([sys.executable, "-m", "lerobot_blindfold.tools.check_layers"], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 1 and "layering problem(s)" in proc.stdout


def test_check_layers_catches_type_checking_circles_and_game_names(tmp_path: Path) -> None:
    """A circle hidden under ``if TYPE_CHECKING:`` is still a circle; a game's name as a literal above the games
    (not in a docstring or a longer string) is a place a new game would have to be added by hand."""
    pkg = tmp_path / "lerobot_blindfold"
    shutil.copytree(PKG, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    with open(pkg / "levels.py", "a") as f:  # levels is imported by envs at module level
        f.write("\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from lerobot_blindfold.registration import x\n")
    with open(pkg / "registration.py", "a") as f:
        f.write("\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from lerobot_blindfold.levels import y\n")
    with open(pkg / "metrics.py", "a") as f:
        f.write('\ndef _is_maze(game: str) -> bool:\n    """Is it "maze"?"""\n    return game == "maze"  # a maze\n')
    problems = check(pkg)
    assert "import circle between modules: lerobot_blindfold.levels <-> lerobot_blindfold.registration" in problems
    named = [p for p in problems if "names a game" in p]
    assert len(named) == 1 and named[0].startswith("lerobot_blindfold/metrics.py:") and "'maze'" in named[0], named
    assert game_name_literals(pkg) == [named[0].split(" names a game")[0]]


def test_check_layers_catches_lazy_circles(tmp_path: Path) -> None:
    """Two modules that import each other inside functions are a circle too: it only works because one side waits."""
    pkg = tmp_path / "lerobot_blindfold"
    shutil.copytree(PKG, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    with open(pkg / "envs" / "facts.py", "a") as f:  # envs.configs imports facts (via the env configs) at the top
        f.write("\n\ndef _registered():\n    from lerobot_blindfold.envs import configs\n    return configs\n")
    problems = check(pkg)
    assert any(p.startswith("import circle between modules:") and "lerobot_blindfold.envs.facts" in p
               and "lerobot_blindfold.envs.configs" in p for p in problems), problems

