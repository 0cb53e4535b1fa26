"""The experiment's encoder-pretraining stage (``experiments.pretrain``): training shapes only, cached by its key,
rebuilt on a changed setting, refused where it cannot apply; its frames carry the simulator's labels."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lerobot_blindfold.envs.peg_config as peg_config
from lerobot_blindfold.envs.configs import BlindfoldPegEnv
from lerobot_blindfold.experiments.config import encode_config, encode_env
from lerobot_blindfold.experiments.pretrain import EncoderPretrainConfig, check_shapes, run_stage, stage_key
from lerobot_blindfold.experiments.resume import check_resume
from lerobot_blindfold.experiments.run import Experiment, parse_args
from lerobot_blindfold.peg.exploration import LABELS

TINY = EncoderPretrainConfig(enabled=True, episodes_per_shape=1, episode_steps=3, steps=2, batch_size=4, holdout=0.4)


def _env(**kw) -> BlindfoldPegEnv:
    return BlindfoldPegEnv(**{"train_shapes": "square,star", "unseen_shapes": "circle", "image_size": 16, **kw})


@pytest.fixture
def explorer_calls(monkeypatch) -> list[tuple]:
    """The peg explorer, its calls counted."""
    calls: list[tuple] = []
    real = peg_config.exploration_frames

    def counted(env_cfg, *args):
        calls.append((env_cfg.train_shape_list, *args))
        return real(env_cfg, *args)

    monkeypatch.setattr(peg_config, "exploration_frames", counted)
    return calls


def test_the_frames_are_of_training_shapes_with_the_simulators_labels(tmp_path, explorer_calls) -> None:
    weights = run_stage(tmp_path, _env(), TINY, downsample=2, env_json=encode_env(_env()))
    data = np.load(weights.parent / "frames.npz")
    assert list(data["shape_names"]) == ["square", "star"] and set(data["shape"].tolist()) == {0, 1}
    assert data["frames"].shape[1:] == (2, 16, 16, 3) and data["frames"].dtype == np.uint8
    labels = data["labels"]
    assert labels.shape == (len(data["shape"]), len(LABELS))
    np.testing.assert_allclose(labels[:, 0] ** 2 + labels[:, 1] ** 2, 1.0, rtol=1e-5)  # yaw as a unit phase
    first = np.flatnonzero(np.diff(np.r_[-1, data["episode"]]))  # each episode's reset frame
    assert np.all(labels[first, 4] == pytest.approx(-5.0))  # tip 10 cm over the board: clipped at 5 cm
    assert np.all(np.abs(labels[first, 2:4]) <= 0.25 + 1e-6)  # within the reset's 5 mm box around the hole
    meta = json.loads((weights.parent / "encoder.json").read_text())
    assert meta["shapes"] == ["square", "star"] and meta["key"] == weights.parent.name
    assert set(meta["held_out_fit"]) >= {"yaw_error_deg", "xy_error_mm", "contact_accuracy", "shape_accuracy"}
    # The same seed gives the same exploration.
    again = peg_config.exploration_frames(_env(), 1, 3, 0)
    np.testing.assert_array_equal(again["frames"], data["frames"])


def test_a_rerun_reuses_the_encoder_and_a_changed_setting_rebuilds_it(tmp_path, explorer_calls) -> None:
    first = run_stage(tmp_path, _env(), TINY, downsample=2, env_json=encode_env(_env()))
    stamp = first.stat().st_mtime_ns
    again = run_stage(tmp_path, _env(), TINY, downsample=2, env_json=encode_env(_env()))
    assert again == first and len(explorer_calls) == 1
    assert first.stat().st_mtime_ns == stamp  # not rewritten
    for changed, env, downsample in ((EncoderPretrainConfig(**{**TINY.__dict__, "steps": 3}), _env(), 2),
                                     (TINY, _env(clearance_mm=0.5), 2), (TINY, _env(), 1)):
        other = run_stage(tmp_path, env, changed, downsample, env_json=encode_env(env))
        assert other != first and other.exists()
    assert len(explorer_calls) == 4  # each changed setting explored anew (a new key, a new folder)
    assert first.exists()  # and the old encoder is left as it was


def test_a_planted_frame_of_an_unseen_shape_is_refused(tmp_path) -> None:
    env = _env()
    folder = tmp_path / stage_key(TINY, encode_env(env), 2)
    folder.mkdir(parents=True)
    frames = np.zeros((4, 2, 16, 16, 3), np.uint8)
    labels = np.tile(np.array([0, 1, 0, 0, -5, 0], np.float32), (4, 1))
    np.savez(folder / "frames.npz", frames=frames, labels=labels, shape=np.array([0, 0, 1, 2], np.int16),
             episode=np.arange(4, dtype=np.int32), shape_names=np.array(["square", "star", "circle"]),
             period_deg=np.array([90.0, 72.0, np.nan]))
    with pytest.raises(ValueError, match=r"outside the training suite \['square', 'star'\]: \{'circle': 1\}"):
        run_stage(tmp_path, env, TINY, downsample=2, env_json=encode_env(env))
    assert not (folder / "resnet10.safetensors").exists()  # nothing trained on it
    with pytest.raises(ValueError, match=r"unnamed shape indices"):  # an index past the names is refused too
        check_shapes(["square"], np.array([0, 1]), ("square",))


def test_the_experiment_runs_the_stage_before_training_and_refuses_what_cannot_apply(tmp_path) -> None:
    cfg = parse_args(["--preset=peg-tiny", "--pretrain.enabled=true", f"--output_dir={tmp_path}"])
    assert (cfg.policy.image_encoder, cfg.policy.freeze_image_encoder) == ("resnet10", True)
    jobs = {j.key: j for j in Experiment(cfg).jobs()}
    assert ("pretrain",) in jobs and all(("pretrain",) in j.after for k, j in jobs.items() if k[0] == "run")
    assert ("pretrain",) not in {j.key for j in Experiment(parse_args(["--preset=peg-tiny",
                                                                        f"--output_dir={tmp_path}"])).jobs()}
    with pytest.raises(SystemExit, match=r"needs a game with an explorer.*--env.type=blindfold_maze has none"):
        parse_args(["--preset=maze-tiny", "--pretrain.enabled=true"])
    with pytest.raises(SystemExit, match=r"drop --policy.image_encoder='impala'"):
        parse_args(["--preset=peg-tiny", "--pretrain.enabled=true", "--policy.image_encoder=impala"])
    with pytest.raises(SystemExit, match=r"--pretrain.steps=0 must be >= 1"):
        parse_args(["--preset=peg-tiny", "--pretrain.enabled=true", "--pretrain.steps=0"])
    # A folder whose runs trained on one encoder does not resume with another.
    (tmp_path / "config.json").write_text(json.dumps(encode_config(cfg)))
    check_resume(tmp_path, encode_config(cfg))
    changed = parse_args(["--preset=peg-tiny", "--pretrain.enabled=true", "--pretrain.steps=9"])
    with pytest.raises(ValueError, match=r"--pretrain.steps=9 here but 800 in its config.json"):
        check_resume(tmp_path, encode_config(changed))


def test_the_forecast_counts_the_stage_and_each_runs_first_encoding(tmp_path) -> None:
    from lerobot_blindfold.experiments.forecast import Pace, _pretrain_s, forecast

    exp = Experiment(parse_args(["--preset=peg-tiny", "--pretrain.enabled=true", "--pretrain.steps=2",
                                 "--pretrain.batch_size=2", f"--output_dir={tmp_path}"]))
    base = dict(record_frame_s=1.0, demo_steps={"informed": 5.0, "blindfolded": 9.0}, train_step_s=1.0,
                eval_frame_s=0.0, env_frame_s=0.0, episode_frames=10.0)
    plain = forecast(exp, exp.jobs(), Pace(**base))
    fc = forecast(exp, exp.jobs(), Pace(**base, encode_frame_s=0.5, pretrain_s=30.0))
    assert fc.costs[("pretrain",)] == 30.0 and plain.costs[("pretrain",)] == 0.0
    for arm, steps in (("informed", 5.0), ("blindfolded", 9.0)):  # 2 demonstrations x steps frames, 0.5 s each
        assert fc.costs[("run", arm, 0)] - plain.costs[("run", arm, 0)] == pytest.approx(2 * steps * 0.5)
    # Measured: the exploration at the recorder's pace per frame plus the optimiser steps; none once on disk.
    measured = _pretrain_s(exp, record_frame_s=0.0)
    assert measured > 0.0
    # peg-tiny trains on one shape: 60 exploration episodes of 41 frames, 1 s each here
    assert _pretrain_s(exp, record_frame_s=1.0) - measured == pytest.approx(60 * 41, abs=5)
    exp.encoder_weights().parent.mkdir(parents=True)
    exp.encoder_weights().write_bytes(b"")
    assert _pretrain_s(exp, record_frame_s=1.0) == 0.0
