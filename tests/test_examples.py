"""Every example runs headless in its fast mode (LEROBOT_BLINDFOLD_EXAMPLES_FAST=1), in order, in a fresh folder,
and produces what its docstring promises."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ORDER = ["play_blindfolded.py", "record_and_inspect.py", "train_and_evaluate.py", "custom_blindfold.py",
         "results_notebook.py"]
PRODUCES = {  # file each example must leave under its outputs/examples/, and lines its output must contain
    "play_blindfolded.py": ("play_blindfolded/peg.png", "the operator's view"),
    "record_and_inspect.py": ("maze_bf/meta/blindfold.json", "first stored frame equals the raw observation: True"),
    "train_and_evaluate.py": ("train_and_evaluate/checkpoints/last/pretrained_model/model.safetensors",
                              "unseen_levels: mean return"),
    "custom_blindfold.py": ("custom_blindfold/experiment/results.json", "'type': 'cone'", "the cone arm: 2 demonstrations",
                            "the blindfolded expert took"),
    "results_notebook.py": ("results_notebook.png", "random-moves (baseline)"),
}


def test_every_example_is_listed() -> None:
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(ORDER)


@pytest.mark.slow
def test_examples_run_in_fast_mode(tmp_path) -> None:
    env = {**os.environ, "LEROBOT_BLINDFOLD_EXAMPLES_FAST": "1", "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl",
           "SDL_VIDEODRIVER": "dummy"}
    walls = {}
    for name in ORDER:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=240)
        walls[name] = time.perf_counter() - t0
        assert proc.returncode == 0, f"{name}:\n{proc.stdout[-1500:]}\n{proc.stderr[-3000:]}"
        produced, *lines = PRODUCES[name]
        assert (tmp_path / "outputs" / "examples" / produced).exists(), name
        for line in lines:
            assert line in proc.stdout, f"{name}:\n{proc.stdout[-2000:]}"
    print(walls)
