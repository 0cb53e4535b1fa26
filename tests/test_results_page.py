"""The results page is written by code from the run summaries in docs/results/, so its numbers cannot drift from
their runs: the committed page and every results block are what ``lerobot-blindfold-results render`` writes, each
summary's comparisons are the ones its own episodes give, and ``add`` keeps a run without its paths."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lerobot_blindfold.experiments import results_page
from lerobot_blindfold.experiments.report import compare

REPO = Path(__file__).resolve().parents[1]


def test_the_committed_pages_are_what_render_writes() -> None:
    pages = results_page.rendered(REPO)
    assert REPO / "docs" / "results.md" in pages
    stale = [str(p.relative_to(REPO)) for p, text in pages.items() if p.read_text() != text]
    assert not stale, f"run `lerobot-blindfold-results render`: {stale} differ from what it writes"
    assert results_page.main(["render", "--check"]) == 0


@pytest.mark.parametrize("name", sorted(p.stem for p in (REPO / "docs" / "results").glob("*.json")))
def test_each_summary_agrees_with_its_own_episodes(name: str) -> None:
    summary = json.loads((REPO / "docs" / "results" / f"{name}.json").read_text())
    r = results_page.results_of(summary)
    assert r.output_dir == "" and not any("/" in a.dataset for a in r.arms.values())  # no machine's paths
    assert {"commit", "machine", "command", "wall_s"} <= summary["provenance"].keys()
    unseen, per = r.unseen_suite, r.score.per_success
    for arm, a in r.arms.items():
        for suite in r.suites:  # the mean over seeds is the mean of the seeds' scores
            assert np.isclose(a.final[suite][0], np.mean(a.final_scores[suite]))
        assert np.isclose(a.final[unseen][0], per * np.mean(a.final_episode_successes[unseen]))
    for key, c in r.unseen_comparisons.items():
        arm, ref = key.split(" - ")
        again = compare(r.arms[ref].final_episode_successes[unseen], r.arms[arm].final_episode_successes[unseen], per)
        assert np.allclose([again.diff, *again.ci95, again.p_value], [c.diff, *c.ci95, c.p_value]), key
    for key, c in r.unseen_vs_best_baseline.items():
        arm, base = key.split(" - ")
        assert base == r.best_baseline
        again = compare(r.baselines[base].episode_successes[unseen], r.arms[arm].final_episode_successes[unseen], per)
        assert np.isclose(again.diff, c.diff) and np.isclose(again.p_value, c.p_value)
        assert c.above == bool(again.diff > 0 and again.p_value < 0.05)


def _experiment_folder(tmp_path: Path, provenance: dict | None) -> Path:
    """A finished experiment's folder as a run leaves it: results.json with this machine's paths."""
    summary = json.loads(next((REPO / "docs" / "results").glob("maze-quick-*.json")).read_text())
    out = tmp_path / "runs" / "maze-quick"
    data = {**summary["results"], "output_dir": str(out)}
    data["config"] = {**data["config"], "output_dir": str(out)}
    data["arms"] = {n: {**a, "dataset": str(out / "data" / a["dataset"])} for n, a in data["arms"].items()}
    if provenance is not None:
        data["provenance"] = provenance
    out.mkdir(parents=True)
    (out / "results.json").write_text(json.dumps(data))
    return out


def test_add_keeps_a_run_without_its_paths_and_render_fills_the_blocks(tmp_path: Path) -> None:
    prov = {"commit": "abc1234+changes", "machine": "2 cores of a test CPU", "device": "cpu",
            "wall_s": 745.0, "date": "2026-12-25"}
    out = tmp_path / "runs" / "maze-quick"
    prov["command"] = f"lerobot-blindfold-experiment --preset=maze-quick --output_dir={out}"
    out = _experiment_folder(tmp_path, prov)
    repo = tmp_path / "repo"
    (repo / "docs").mkdir(parents=True)
    readme = "# a project\n\n<!-- results:maze-quick-abc1234 -->\nstale\n<!-- /results -->\n\nthe rest\n"
    (repo / "README.md").write_text(readme)
    assert results_page.main(["add", str(out), "--repo", str(repo)]) == 0
    kept = json.loads((repo / "docs" / "results" / "maze-quick-abc1234.json").read_text())
    assert str(tmp_path) not in json.dumps(kept)  # nothing of this machine's paths
    assert kept["provenance"]["commit"] == "abc1234+changes"
    assert kept["provenance"]["command"] == "lerobot-blindfold-experiment --preset=maze-quick"  # no --output_dir

    assert results_page.main(["render", "--check", "--repo", str(repo)]) == 1  # the block is stale
    assert results_page.main(["render", "--repo", str(repo)]) == 0
    assert results_page.main(["render", "--check", "--repo", str(repo)]) == 0
    text = (repo / "README.md").read_text()
    r = results_page.results_of(kept)
    inf = r.arms["informed"].final["unseen_levels"]
    assert f"| informed | " in text and f"{inf[0]:.2f} ± {inf[1]:.2f}" in text and "stale" not in text
    assert text.endswith("<!-- /results -->\n\nthe rest\n") and "12 min 25 s" in text
    assert "](docs/results/maze-quick-abc1234.json)" in text  # the README links its summary from the top
    page = (repo / "docs" / "results.md").read_text()
    assert "## maze-quick-abc1234" in page and "| random-moves (baseline, untrained) |" in page

    (repo / "docs" / "results.md").write_text(page.replace(f"{inf[0]:.2f}", "9.99"))  # a hand edit
    assert results_page.main(["render", "--check", "--repo", str(repo)]) == 1


def test_a_run_that_recorded_no_provenance_needs_it_given(tmp_path: Path, capsys) -> None:
    out = _experiment_folder(tmp_path, None)
    repo = tmp_path / "repo"
    with pytest.raises(SystemExit, match=r"does not record its commit, machine, command, wall_s .*pass --commit, "
                                         r"--machine, --command, --wall$"):
        results_page.main(["add", str(out), "--repo", str(repo)])
    assert not (repo / "docs").exists()  # nothing written
    with pytest.raises(SystemExit, match=r"--wall='12x' is not a duration; write it as 12m25s"):
        results_page.main(["add", str(out), "--wall=12x", "--repo", str(repo)])
    assert results_page.main(["add", str(out), "--repo", str(repo), "--wall=1h7m25s", "--commit=68d07a8",
                              "--machine=2 cores", "--command=lerobot-blindfold-experiment --preset=maze-quick",
                              "--label=rerun"]) == 0
    kept = json.loads((repo / "docs" / "results" / "maze-quick-rerun-68d07a8.json").read_text())
    assert kept["provenance"]["wall_s"] == 4045.0


def test_a_block_naming_no_summary_is_refused(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    shutil.copytree(REPO / "docs" / "results", repo / "docs" / "results")
    (repo / "README.md").write_text("<!-- results:maze-quick-nothing -->\n<!-- /results -->\n")
    with pytest.raises(SystemExit, match=r"README.md: <!-- results:maze-quick-nothing --> names no summary; "
                                         r"choose one of \["):
        results_page.main(["render", "--repo", str(repo)])


def test_this_machine_and_commit_are_named() -> None:
    assert " cores of " in results_page.machine_text()
    assert results_page.commit_text()  # a short hash here (a git checkout), a version elsewhere
    assert results_page.wall_text(745) == "12 min 25 s" and results_page.wall_text(4045) == "1 h 7 min 25 s"
    assert results_page.parse_wall("12m25s") == 745 and results_page.parse_wall("745") == 745


def test_the_scaling_rows_are_the_maze_runs_on_100_levels_by_data_size(tmp_path: Path) -> None:
    import copy

    from PIL import Image

    from lerobot_blindfold.experiments.scaling import draw_scaling, render_scaling_block, scaling_rows

    summaries = results_page.load_summaries(REPO)
    rows = scaling_rows(summaries)
    kept = {name for name, s in summaries.items() if s["results"]["config"]["env"]["type"] == "blindfold_maze"
            and s["results"]["config"]["env"]["train_levels"] == "0:100"
            and {"informed", "blindfolded"} <= s["results"]["arms"].keys()}
    assert {r.name for r in rows} == kept and len(rows) >= 2
    assert [r.per_level for r in rows if r.player == "optimal"] == sorted(r.per_level for r in rows
                                                                          if r.player == "optimal")
    for r in rows:  # each row is its summary's own comparison, not recomputed
        stored = summaries[r.name]["results"]["unseen_comparisons"]["blindfolded - informed"]
        assert r.versus_informed.diff == pytest.approx(stored["diff"])
    # A maze run on other levels, or a heist run, is not a row.
    other = copy.deepcopy(summaries[rows[0].name])
    other["results"]["config"]["env"]["train_levels"] = "0:200"
    assert scaling_rows({"other": other}) == []
    table = render_scaling_block(summaries)
    assert all(f"[{r.name}]" in table for r in rows) and "heist" not in table
    png = draw_scaling(summaries, tmp_path / "scaling.png")
    with Image.open(png) as im:
        assert im.size[0] > 1000 and im.size[1] > 300
    assert draw_scaling({}, tmp_path / "none.png") is None and not (tmp_path / "none.png").exists()
