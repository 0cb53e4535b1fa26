"""`maze-table8` (the paper's Table 8: BC, BC-ext, BF-BC) end to end at toy size: its three arms, BC-ext's
demonstrations matched to the blindfolded arm's steps, six checkpoints on both suites, and the score-vs-checkpoint
figure with the paper's numbers beside it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from matplotlib.figure import Figure

from lerobot_blindfold.experiments.presets import PAPER_SCORES
from lerobot_blindfold.experiments.run import parse_args, run_experiment

TOY = [
    "--preset=maze-table8", "--env.train_levels=0:4", "--episodes_per_level=2", "--seeds=[0]", "--steps=6",
    "--eval_episodes=2", "--eval_batch_size=2", "--batch_size=4", "--policy.history=4", "--policy.hidden_dim=16",
    "--policy.impala_channels=[4,8,8]",
]


def test_the_preset_is_table_8s_protocol() -> None:
    cfg = parse_args(["--preset=maze-table8"])
    assert cfg.arms == ["informed", "informed-ext", "blindfolded"]
    assert (cfg.env.train_levels, cfg.episodes_per_level, len(cfg.seeds), cfg.eval_points) == ("0:100", 20, 5, 6)
    assert cfg.policy.device == "cpu" and cfg.epochs == 2


@pytest.mark.slow
def test_maze_table8_at_toy_size(tmp_path, monkeypatch) -> None:
    drawn: dict[str, list[dict[str, list]]] = {}  # per figure file, per panel: each legend label's x values
    savefig = Figure.savefig

    def spy(fig: Figure, path, *args, **kwargs):
        panels = []
        for ax in fig.axes:
            handles, labels = ax.get_legend_handles_labels()
            xs = {}
            for handle, label in zip(handles, labels, strict=True):
                line = handle.lines[0] if hasattr(handle, "lines") else handle  # an errorbar is a container
                xs[label] = list(line.get_xdata()) if hasattr(line, "get_xdata") else []
            panels.append(xs)
        drawn[Path(path).name] = panels
        return savefig(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    out = tmp_path / "table8"
    results = run_experiment([*TOY, f"--output_dir={out}"])

    assert list(results["arms"]) == ["informed", "informed-ext", "blindfolded"]
    info = {arm: json.loads((out / "data" / arm / "meta" / "info.json").read_text())
            for arm in ("informed", "informed-ext", "blindfolded")}
    # BC-ext: the informed expert, with the fewest demonstrations per level that reach the blindfolded arm's steps
    # (the optimal informed expert repeats itself on a level, so each extra demonstration per level adds the
    # informed arm's frames / 2).
    blind, ext, inf = (info[a]["total_frames"] for a in ("blindfolded", "informed-ext", "informed"))
    per_level = info["informed-ext"]["total_episodes"] // 4
    assert info["informed-ext"]["total_episodes"] == 4 * per_level and per_level > 2
    assert ext == inf * per_level // 2
    assert ext >= blind > ext - inf // 2
    for arm in results["arms"].values():
        for suite in ("train_levels", "unseen_levels"):
            assert arm["curves"][suite]["steps"] == [1, 2, 3, 4, 5, 6]
    assert set(results["unseen_comparisons"]) == {
        "informed-ext - informed", "blindfolded - informed", "blindfolded - informed-ext"}

    train, unseen = drawn["scores.png"]
    for panel in (train, unseen):
        for arm in ("informed", "informed-ext", "blindfolded"):
            assert panel[arm] == [1, 2, 3, 4, 5, 6]  # one point per checkpoint
    paper = PAPER_SCORES["maze-table8"][1]
    assert {label for label in unseen if label.endswith(": the paper")} == {f"{a}: the paper" for a in paper}
    assert not any(label.endswith(": the paper") for label in train)  # the paper's numbers are unseen-level ones
    table = (out / "results.md").read_text()
    assert "Beside the paper's Table 8" in table and "blindfolded 6.37 ± 0.47" in table
    assert "blindfolded - informed-ext:" in table
