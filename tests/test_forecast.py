"""The experiment foretells its time: a few seconds' measurement of this machine before the first job, a
forecast per job that leaves out what a resumed folder holds, and a progress bar counting forecast seconds."""

from __future__ import annotations

import io

import pytest
from tqdm import tqdm

from lerobot_blindfold.experiments import run as run_module
from lerobot_blindfold.experiments.forecast import Forecast, JobCosts, Pace, forecast
from lerobot_blindfold.experiments.presets import parse_args
from lerobot_blindfold.experiments.run import Experiment, run_experiment

from conftest import TINY_EXPERIMENT as TINY


class Stop(Exception):
    pass


def test_the_forecast_is_printed_before_the_first_job(tmp_path, monkeypatch, capsys) -> None:
    out = tmp_path / "exp"

    def first_job(cfg, out_dir, jobs, progress):  # where the jobs would start: stop here and look
        printed = capsys.readouterr().out
        assert "forecast: about " in printed and " per training step" in printed
        assert not (out_dir / "data").exists() and not (out_dir / "runs").exists()  # nothing recorded yet
        assert isinstance(progress, JobCosts) and progress.bar.total > 0
        raise Stop

    monkeypatch.setattr(run_module, "run_jobs", first_job)
    with pytest.raises(Stop):
        run_experiment([*TINY, "--forecast=true", f"--output_dir={out}"])
    assert not (out / ".forecast").exists()  # the measurement writes nothing


def test_every_job_is_forecast_from_measured_pace(tmp_path) -> None:
    exp = Experiment(parse_args([*TINY, f"--output_dir={tmp_path / 'exp'}"]))
    jobs = exp.jobs()
    fc = forecast(exp, jobs)
    assert set(fc.costs) == {j.key for j in jobs}
    p = fc.pace
    assert p.train_step_s > 0 and p.eval_frame_s > p.env_frame_s > 0 and 1 <= p.episode_frames
    assert set(p.demo_steps) == {"informed", "blindfolded"} and p.demo_steps["blindfolded"] > 0
    runs = {k: v for k, v in fc.costs.items() if k[0] == "run"}
    assert len(runs) == 4 and all(v > 0 for v in runs.values())
    # the wall: at least the longest run, at most every job one after another
    assert max(runs.values()) <= fc.wall_s <= sum(fc.costs.values()) + 1e-9
    assert fc.line().startswith("forecast: about ")


@pytest.mark.slow
def test_a_finished_folder_forecasts_nothing_left(tiny_experiment) -> None:
    out, _ = tiny_experiment
    exp = Experiment(parse_args([*TINY, f"--output_dir={out}"]))
    pace = Pace(record_frame_s=1.0, demo_steps={"informed": 5.0, "blindfolded": 9.0}, train_step_s=1.0,
                eval_frame_s=1.0, env_frame_s=1.0, episode_frames=10.0)
    fc = forecast(exp, exp.jobs(), pace)
    assert all(v == 0 for v in fc.costs.values()), fc.costs
    more = Experiment(parse_args([*TINY, f"--output_dir={out}", "--seeds=[0,1,2]"]))  # a seed added on resume
    fc = forecast(more, more.jobs(), pace)
    assert {k for k, v in fc.costs.items() if v > 0} == {("run", "informed", 2), ("run", "blindfolded", 2),
                                                        ("baseline", "random"), ("baseline", "random-moves")}


def test_the_bar_counts_forecast_seconds_of_finished_jobs_and_running_steps(tmp_path) -> None:
    pace = Pace(1.0, {}, train_step_s=2.0, eval_frame_s=1.0, env_frame_s=1.0, episode_frames=1.0)
    fc = Forecast({("record", "a"): 10.0, ("run", "a", 0): 100.0}, wall_s=110.0, workers=1, pace=pace)
    log = tmp_path / "runs" / "a" / "seed0.train.log"
    log.parent.mkdir(parents=True)
    with tqdm(total=110.0, file=io.StringIO()) as bar:
        progress = JobCosts(bar, fc, {"a/seed0": ("run", "a", 0)})
        progress.finished(("record", "a"))
        assert bar.n == 10.0
        log.write_text("step 10/40 [00:01<00:03]\n")  # a quarter of its 40 steps: 40 x 2 s of its 100 s
        progress.running(tmp_path)
        assert bar.n == pytest.approx(10.0 + 80.0 / 4)
        progress.finished(("run", "a", 0))
        assert bar.n == pytest.approx(110.0)
