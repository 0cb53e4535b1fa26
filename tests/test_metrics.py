"""Exploration metrics from recorded datasets (steps, coverage, state-visitation entropy)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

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


# -- issue 26: metrics checks what it reads with the recorder's own checks ----------------------------------------
@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("metrics") / "ds"
    Recorder(RecordConfig(
        env=BlindfoldMazeEnv(train_levels="0:3"), expert=InformedExpertConfig(), blindfold=NoBlindfoldConfig(),
        dataset=RecordDatasetConfig(root=str(root)), progress=False,
    )).run()
    return root


def _cut(path: Path, size: int) -> None:
    path.write_bytes(path.read_bytes()[:size])


def _drop_episode_row(root: Path) -> None:
    meta = json.loads((root / "meta" / "blindfold.json").read_text())
    meta["episodes"].pop()
    (root / "meta" / "blindfold.json").write_text(json.dumps(meta))


def _data_file(root: Path) -> Path:
    return sorted((root / "data").rglob("*.parquet"))[0]


DAMAGES = {  # what is done to a copy of a sound dataset -> the one line that must name it
    "truncated data parquet": (lambda r: _cut(_data_file(r), _data_file(r).stat().st_size // 2),
                               r"data/chunk-000/file-000.parquet is unreadable"),
    "deleted data file": (lambda r: _data_file(r).unlink(), r"data/ holds 0 rows but meta/info.json says total_frames="),
    "garbage blindfold.json": (lambda r: (r / "meta" / "blindfold.json").write_text("{garbage"),
                               r"meta/blindfold.json is not valid JSON"),
    "blindfold.json of another shape": (lambda r: (r / "meta" / "blindfold.json").write_text("[1, 2]"),
                                        r"meta/blindfold.json has no 'env' dict"),
    "deleted info.json": (lambda r: (r / "meta" / "info.json").unlink(), r"meta/info.json is missing"),
    "blindfold.json lists 2 of 3": (_drop_episode_row,
                                    r"meta/blindfold.json lists 2 episodes but meta/info.json says total_episodes=3"),
    "episodes parquet cut to 100 bytes": (
        lambda r: _cut(sorted((r / "meta" / "episodes").rglob("*.parquet"))[0], 100),
        r"meta/episodes/chunk-000/file-000.parquet is unreadable"),
    "episodes only in the journal": (lambda r: (r / ".journal" / "5-r000.npz").write_bytes(b""),
                                     r"1 finished episodes are in .journal/ but not in the dataset"),
    "an interrupted append": (lambda r: (r / ".snapshot").mkdir(), r"an append to it was interrupted"),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_metrics_refuses_a_damaged_dataset_in_one_line_naming_it(small_dataset, tmp_path, capsys, damage) -> None:
    root = tmp_path / "ds"
    shutil.copytree(small_dataset, root)
    do, message = DAMAGES[damage]
    do(root)
    with pytest.raises(SystemExit) as exc:
        run([str(small_dataset), str(root), "--json", str(tmp_path / "m.json")])
    line = str(exc.value)
    assert "\n" not in line and re.match(rf"error: (cannot read )?{re.escape(str(root))}(: | )", line), line
    assert re.search(message, line), line
    assert capsys.readouterr().out == ""  # no table, not even the sound dataset's row
    assert not (tmp_path / "m.json").exists()


def test_metrics_json_into_a_missing_folder_is_refused_before_anything(small_dataset, tmp_path, capsys) -> None:
    target = tmp_path / "missing" / "m.json"
    with pytest.raises(SystemExit, match=rf"error: --json={re.escape(str(target))} cannot be written "
                                         rf"\({re.escape(str(target.parent))} is no writable folder\)"):
        run([str(small_dataset), "--json", str(target)])
    assert capsys.readouterr().out == "" and not target.parent.exists()
    (m,) = run([str(small_dataset), "--json", str(tmp_path / "m.json")])  # the sound dataset still reads
    assert m["episodes"] == 3 and json.loads((tmp_path / "m.json").read_text())[0]["episodes"] == 3
