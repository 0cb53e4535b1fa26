"""The GPU check runs end to end on the CPU with tiny settings (the same code path a GPU run takes)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_check.py"


@pytest.mark.slow
def test_gpu_check_tiny_on_cpu(tmp_path, capsys) -> None:
    spec = importlib.util.spec_from_file_location("gpu_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rows = module.main(["--device=cpu", "--tiny", f"--data-dir={tmp_path}"])
    trained = [r for r in rows if "setting" in r]
    assert {(r["setting"], r["precision"]) for r in trained} == {
        (s, p) for s in ("maze-paper", "peg-k2") for p in ("fp32", "bf16 autocast")}
    assert all(r["samples_per_s"] > 0 and r["frames_per_s"] > 0 for r in trained)
    projected = {r["preset"]: r for r in rows if "preset" in r}
    assert set(projected) == {"maze-paper", "heist-paper", "peg-k2"}
    assert projected["maze-paper"]["runs"] == 20 and projected["peg-k2"]["runs"] == 6
    assert all(r["train_h"] > 0 and r["runs_per_gpu"] >= 1 for r in projected.values())
    out = capsys.readouterr().out
    assert "| maze-paper | bf16 autocast |" in out and "runs per GPU" in out


def test_gpu_check_refuses_cuda_without_a_device(monkeypatch) -> None:
    import torch

    spec = importlib.util.spec_from_file_location("gpu_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit, match="no CUDA device"):
        module.main(["--device=cuda"])
