"""One training run over two processes with LeRobot's accelerate path (DDP over gloo on the CPU)."""

from __future__ import annotations

import re

import pytest

from lerobot_blindfold.experiments.run import run_experiment

TINY = [
    "--preset=maze-tiny", "--env.train_levels=0:6", "--episodes_per_level=1", "--arms=[informed]", "--seeds=[0]",
    "--baselines=[]", "--steps=8", "--eval_points=2", "--eval_episodes=3", "--eval_batch_size=3",
]


@pytest.mark.slow
def test_accelerate_launch_trains_on_two_processes_and_its_checkpoints_evaluate(tmp_path) -> None:
    out = tmp_path / "exp"
    results = run_experiment([*TINY, "--train_launcher=accelerate", "--processes_per_run=2", f"--output_dir={out}"])
    log = (out / "runs" / "informed" / "seed0.train.log").read_text()
    assert re.search(r"Effective batch size: 2 x 2 = 4", log), log[-2000:]  # maze-tiny's batch of 4, halved
    informed = results["arms"]["informed"]
    assert informed["final_step"] == 8 and informed["curves"]["train_levels"]["steps"] == [4, 8]
    assert all(0.0 <= s <= 10.0 for s in informed["final_scores"]["unseen_levels"])


def test_processes_per_run_must_divide_the_batch_and_need_accelerate() -> None:
    from lerobot_blindfold.experiments.config import ExperimentConfig

    with pytest.raises(ValueError, match="processes_per_run=3 must be >= 1 and divide batch_size=16"):
        ExperimentConfig(train_launcher="accelerate", processes_per_run=3, batch_size=16)
    with pytest.raises(ValueError, match="needs --train_launcher=accelerate"):
        ExperimentConfig(processes_per_run=2)
    with pytest.raises(ValueError, match="launcher='slurm' is not valid"):
        ExperimentConfig(launcher="slurm")
