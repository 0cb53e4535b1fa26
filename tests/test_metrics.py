"""Exploration metrics from recorded datasets (steps, coverage, state-visitation entropy)."""

from __future__ import annotations

import numpy as np

from lerobot_blindfold.blindfolds.config import LocalViewConfig, NoBlindfoldConfig
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig
from lerobot_blindfold.metrics import run, visitation
from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder


def test_visitation_formulas() -> None:
    assert visitation([(0, 0), (0, 1), (0, 2), (0, 3)], 8) == {"coverage": 0.5, "entropy": 2.0}
    m = visitation([(0, 0), (0, 0), (0, 0), (1, 0)], 4)
    assert m["coverage"] == 0.5 and np.isclose(m["entropy"], -(0.75 * np.log2(0.75) + 0.25 * np.log2(0.25)))


def test_metrics_table_from_recorded_datasets(tmp_path, capsys) -> None:
    roots = []
    for name, expert, blindfold in (
        ("informed", InformedExpertConfig(), NoBlindfoldConfig()),
        ("blindfolded", BlindfoldedExpertConfig(), LocalViewConfig()),
    ):
        root = tmp_path / name
        Recorder(RecordConfig(
            env=BlindfoldMazeEnv(train_levels="0:15"), expert=expert, blindfold=blindfold,
            dataset=RecordDatasetConfig(root=str(root)), progress=False,
        )).run()
        roots.append(root)
    informed, blind = run([str(r) for r in roots] + ["--json", str(tmp_path / "m.json")])
    out = capsys.readouterr().out
    assert "| informed | none |" in out and "| blindfolded | local_view |" in out
    # A shortest path in a perfect maze visits each cell once: entropy = log2(#cells), coverage = #cells / open.
    for row in informed["per_episode"]:
        assert np.isclose(row["entropy"], np.log2(row["steps"] + 1))
    assert blind["summary"]["steps"][0] > informed["summary"]["steps"][0]
    assert blind["summary"]["coverage"][0] > informed["summary"]["coverage"][0]
    assert all(0 < r["coverage"] <= 1 for r in blind["per_episode"])
    assert informed["success"] == blind["success"] == 1.0


def test_peg_yaw_metrics_wrap_and_histogram() -> None:
    from lerobot_blindfold.metrics import yaw_metrics

    yaws = np.array([0.0, 0.5, -0.5, 2.5, 3.1, -3.1])  # the last step crosses +-pi: 0.083 rad, not 6.2
    # A gripper pointing down (180 deg about x), then turned by yaw about world z: q = Rz(yaw) * Rx(pi).
    quats = np.stack([np.zeros_like(yaws), np.cos(yaws / 2), np.sin(yaws / 2), np.zeros_like(yaws)], axis=1)
    m = yaw_metrics(quats)
    travelled = 0.5 + 1.0 + 3.0 + 0.6 + (2 * np.pi - 6.2)
    assert np.isclose(m["coverage"], travelled / (2 * np.pi))
    assert np.isclose(m["entropy"], np.log2(6))  # six yaws, six different bins of 20
    still = yaw_metrics(np.tile([1.0, 0.0, 0.0, 0.0], (10, 1)))
    assert still == {"coverage": 0.0, "entropy": 0.0}


def test_success_rate_counts_the_attempts_that_were_not_kept(tmp_path) -> None:
    """With keep_failed=false the dataset holds successes only; the expert's success rate still counts every try."""
    root = tmp_path / "short"
    Recorder(RecordConfig(
        env=BlindfoldMazeEnv(train_levels="0:15"), expert=InformedExpertConfig(), blindfold=NoBlindfoldConfig(),
        dataset=RecordDatasetConfig(root=str(root)), keep_failed=False, max_steps=10, progress=False,
    )).run()
    (m,) = run([str(root)])
    assert 0 < m["episodes"] < 15  # some levels need more than 10 steps
    assert np.isclose(m["success"], m["episodes"] / 15)
