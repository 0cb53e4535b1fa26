"""The experiment trains on the best device this machine has (cuda, then mps, then cpu: LeRobot's order) unless
--policy.device names one, and says which it took. CUDA and MPS machines are faked: nothing runs on them."""

from __future__ import annotations

import pytest
import torch

from lerobot_blindfold.experiments.config import encode_config
from lerobot_blindfold.experiments.run import parse_args, run_experiment


@pytest.fixture
def machine(monkeypatch):
    """``machine(cuda=..., mps=...)``: what torch reports this machine has."""
    def fake(cuda: bool = False, mps: bool = False) -> None:
        monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
        monkeypatch.setattr(torch.backends.mps, "is_available", lambda: mps)
        monkeypatch.setattr(torch.xpu, "is_available", lambda: False)
    return fake


@pytest.mark.parametrize(("cuda", "mps", "device"), [(True, True, "cuda"), (False, True, "mps"), (False, False, "cpu")])
def test_the_best_device_is_taken(machine, cuda, mps, device) -> None:
    machine(cuda=cuda, mps=mps)
    for preset in ("maze-quick", "heist-cpu", "peg-cpu"):
        cfg = parse_args([f"--preset={preset}"])
        assert cfg.policy.device == device and cfg.device_chosen_here
        assert encode_config(cfg)["policy"]["device"] == device  # what lerobot-train and the evaluation get


@pytest.mark.parametrize("given", ["cpu", "mps"])
def test_a_named_device_wins(machine, given) -> None:
    machine(cuda=True, mps=True)
    cfg = parse_args(["--preset=maze-quick", f"--policy.device={given}"])
    assert cfg.policy.device == given and not cfg.device_chosen_here
    paper = parse_args(["--preset=maze-paper"])  # a GPU preset names its device
    assert paper.policy.device == "cuda" and not paper.device_chosen_here


def test_the_console_says_which_device_before_anything_runs(machine, capsys, tmp_path) -> None:
    machine(cuda=True)
    a_file = tmp_path / "results"
    a_file.write_text("")
    with pytest.raises(SystemExit, match="is a file, not a folder"):  # refused before any job: nothing runs on cuda
        run_experiment(["--preset=maze-tiny", f"--output_dir={a_file}"])
    out = capsys.readouterr().out
    assert "device: cuda (the first of cuda, mps, xpu, cpu this machine has; --policy.device=... to choose)" in out
    with pytest.raises(SystemExit):
        run_experiment(["--preset=maze-tiny", "--policy.device=cpu", f"--output_dir={a_file}"])
    assert "device: cpu (as --policy.device says)" in capsys.readouterr().out
