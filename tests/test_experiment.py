"""The experiment command end to end on a tiny preset: record, lerobot-train, evaluate, report, resume."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from lerobot_blindfold.experiments.config import Arm, ExperimentConfig
from lerobot_blindfold.experiments.report import compare
from lerobot_blindfold.experiments.run import parse_args, run_experiment

TINY = [
    "--preset=maze-tiny", "--train_levels=0:6", "--episodes_per_level=1", "--seeds=[0,1]", "--steps=8",
    "--eval_points=2", "--eval_episodes=3", "--eval_batch_size=3",
]


@pytest.mark.slow
def test_tiny_experiment_end_to_end_and_resume(tmp_path) -> None:
    out = tmp_path / "exp"
    results = run_experiment([*TINY, f"--output_dir={out}"])
    saved = json.loads((out / "results.json").read_text())
    assert saved["arms"].keys() == {"informed", "blindfolded"}
    informed, blind = saved["arms"]["informed"], saved["arms"]["blindfolded"]
    assert informed["demonstrations"] == blind["demonstrations"] == 6
    assert informed["demo_success"] == blind["demo_success"] == 1.0
    assert blind["exploration"]["steps"][0] > informed["exploration"]["steps"][0]
    for arm in (informed, blind):
        assert arm["final_step"] == 8
        for suite in ("train_levels", "unseen_levels"):
            assert arm["curves"][suite]["steps"] == [4, 8]
            assert len(arm["final_scores"][suite]) == 2  # one score per training seed
            assert all(0.0 <= s <= 10.0 for s in arm["final_scores"][suite])
            successes = arm["final_episode_successes"][suite]
            assert len(successes) == 6  # 2 seeds x 3 episodes
            # The score is 10 x the success rate of the same episodes.
            assert np.isclose(np.mean(arm["final_scores"][suite]), 10 * np.mean(successes))
    assert "blindfolded - informed" in saved["unseen_comparisons"]
    table = (out / "results.md").read_text()
    assert "| informed | 6 |" in table and "| blindfolded | 6 |" in table
    for png in ("scores.png", "exploration.png"):
        with Image.open(out / png) as im:
            assert im.size[0] > 400 and im.size[1] > 200
    assert json.loads(json.dumps(results["arms"]["informed"]["final"])) == saved["arms"]["informed"]["final"]

    # Re-running reuses every recording, checkpoint and evaluation.
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.suffix in (".json", ".log", ".safetensors")
              and p.name != "results.json" and p.parent != out}
    again = run_experiment([*TINY, f"--output_dir={out}"])
    assert json.loads(json.dumps(again["arms"]["blindfolded"]["final"])) == saved["arms"]["blindfolded"]["final"]
    changed = [p for p, t in stamps.items() if p.stat().st_mtime_ns != t]
    assert not changed, changed


def test_presets_and_overrides() -> None:
    cfg = parse_args(["--preset=maze-quick", "--steps=7"])
    assert cfg.steps == 7 and cfg.train_levels == "0:100" and cfg.arms == ["informed", "blindfolded"]
    assert parse_args(["--preset=maze-100"]).arms == ["informed", "informed-ext", "blindfolded"]
    with pytest.raises(SystemExit, match="maze-quick"):
        parse_args(["--preset=nope"])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"train_levels": "0:300", "unseen_levels": "250:max"}, "overlap"),
        ({"arms": ["informed", "peeking"]}, "unknown arm 'peeking'"),
        ({"arms": ["informed-ext"]}, "add 'blindfolded'"),
        ({"game": "pong"}, "game='pong'"),
    ],
)
def test_bad_settings_raise_clear_errors(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        ExperimentConfig(**kwargs)


def test_arm_names() -> None:
    assert Arm.parse("blindfolded@0.1") == Arm("blindfolded@0.1", "blindfolded", radius=0.1)
    with pytest.raises(ValueError, match="positive number"):
        Arm.parse("blindfolded@-1")


def test_comparison_statistics() -> None:
    c = compare([True] * 20 + [False] * 80, [True] * 60 + [False] * 40)
    assert np.isclose(c["diff"], 4.0) and c["ci95"][0] > 0 and c["p_value"] < 1e-6
    same = compare([True, False] * 50, [False, True] * 50)
    assert same["diff"] == 0 and same["p_value"] == 1.0
