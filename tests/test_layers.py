"""The simulators are pure: the game cores, the peg env and its game-side parts import neither torch, LeRobot nor
draccus (each module is imported alone in a fresh interpreter), so they stay usable and fast without them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "lerobot_blindfold"
SIMULATORS = sorted(
    [f"lerobot_blindfold.procgen.{p.stem}" for p in (PKG / "procgen").glob("*.py") if p.stem != "__init__"]
    + [f"lerobot_blindfold.peg.{m}" for m in ("env", "scene", "controller", "shapes", "meshes", "perception", "mask",
                                              "experts")]
    + ["lerobot_blindfold.blindfolds.masks", "lerobot_blindfold.experts.base", "lerobot_blindfold.experts.maze",
       "lerobot_blindfold.experts.heist"]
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


@pytest.mark.parametrize("module", ["lerobot_blindfold.peg.evaluate_experts", "lerobot_blindfold.peg.teleop"])
def test_game_side_tools_load_no_torch_or_lerobot(module) -> None:
    assert loaded_frameworks(module, ("torch", "lerobot")) == []
