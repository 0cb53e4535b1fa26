"""The experiment command end to end on a tiny preset: record, lerobot-train, evaluate, report, resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import draccus
import numpy as np
import pytest
from PIL import Image

from lerobot_blindfold.blindfolds.config import HoleMaskConfig, LocalViewConfig, NoBlindfoldConfig
from lerobot_blindfold.envs.configs import BlindfoldHeistEnv, BlindfoldMazeEnv, BlindfoldPegEnv
from lerobot_blindfold.experiments.config import (
    ArmConfig,
    ExperimentConfig,
    encode_config,
    env_from_config,
    parse_arm,
    upgrade_config,
)
from lerobot_blindfold.experiments.report import compare
from lerobot_blindfold.experiments.resume import check_resume
from lerobot_blindfold.experiments.run import parse_args, run_experiment

from conftest import TINY_EXPERIMENT as TINY


@pytest.mark.slow
def test_tiny_experiment_end_to_end_and_resume(tiny_experiment, monkeypatch) -> None:
    out, results = tiny_experiment
    saved = json.loads((out / "results.json").read_text())
    assert saved["arms"].keys() == {"informed", "blindfolded"}
    # where the numbers came from, for the results page: the command as run, this checkout, this machine
    prov = saved["provenance"]
    assert prov["command"].startswith("lerobot-blindfold-experiment --preset=maze-tiny ") and prov["wall_s"] > 0
    assert prov["device"] == "cpu" and " cores of " in prov["machine"] and prov["commit"]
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
    for arm in saved["arms"].values():  # every evaluated checkpoint: a game's return never exceeds 10
        for curve in arm["curves"].values():
            assert all(0.0 <= m <= 10.0 for m in curve["mean"])
    for path in (out / "evals").rglob("*.json"):
        for suite in json.loads(path.read_text()).values():
            assert 0.0 <= suite["score"] <= 10.0 and np.isclose(suite["score"], 10 * suite["success"]), path
    assert "blindfolded - informed" in saved["unseen_comparisons"]
    # Baselines: untrained, on the clones' very levels (one random stream per training seed).
    assert saved["baselines"].keys() == {"random", "random-moves"}
    clone_eval = json.loads((out / "evals" / "informed" / "seed0" / "00000008.json").read_text())
    for kind in ("random", "random-moves"):
        for seed in (0, 1):
            base = json.loads((out / "evals" / kind / f"seed{seed}.json").read_text())
            for suite in ("train_levels", "unseen_levels"):
                assert base[suite]["n_episodes"] == clone_eval[suite]["n_episodes"] == 3
    assert saved["best_baseline"] in saved["baselines"]
    assert set(saved["unseen_vs_best_baseline"]) == {f"{a} - {saved['best_baseline']}" for a in ("informed", "blindfolded")}
    for arm in (informed, blind):
        assert all(step in (4, 8) for step in arm["selected_steps"])
    table = (out / "results.md").read_text()
    assert "| random (baseline, untrained) |" in table and "Selected checkpoints" in table
    assert "| informed | 6 |" in table and "| blindfolded | 6 |" in table
    assert "**maze-tiny is a pipeline check" in table.split("\n| arm |")[0]  # its caption: the scores measure nothing
    for arm in (informed, blind):  # lerobot-train's loss and accuracy, read off its log every save_freq // 2 steps
        assert arm["training"]["steps"] == [2, 4, 6, 8] and arm["training"]["metric"] == "accuracy"
        assert all(0 <= v <= 1 for v in arm["training"]["value"]) and all(x > 0 for x in arm["training"]["loss"])
    for png in ("scores.png", "exploration.png", "training.png"):
        with Image.open(out / png) as im:
            assert im.size[0] > 400 and im.size[1] > 200
    assert json.loads(json.dumps(results["arms"]["informed"]["final"])) == saved["arms"]["informed"]["final"]
    # results.json is the typed results' JSON, and reads back into them unchanged; the table renders from them.
    from lerobot_blindfold.experiments.report import markdown
    from lerobot_blindfold.experiments.results import Results

    typed = Results.from_json(saved)
    assert json.loads(json.dumps(typed.to_json())) == saved
    assert markdown(typed) + "\n" == table and typed.arms["blindfolded"].curves["train_levels"].steps == [4, 8]

    # Re-running reuses every recording, checkpoint and evaluation.
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.suffix in (".json", ".log", ".safetensors")
              and p.name != "results.json" and p.parent != out}
    import lerobot_blindfold.experiments.run as run_module

    reads = iter(["abc1234"])  # a commit made while it runs is not the code that ran
    monkeypatch.setattr(run_module, "commit_text", lambda: next(reads, "def5678+changes"))
    again = run_experiment([*TINY, f"--output_dir={out}"])
    assert again["provenance"]["commit"] == "abc1234"
    monkeypatch.undo()
    assert json.loads(json.dumps(again["arms"]["blindfolded"]["final"])) == saved["arms"]["blindfolded"]["final"]
    changed = [p for p, t in stamps.items() if p.stat().st_mtime_ns != t]
    assert not changed, changed

    # A rerun whose settings would change what a cached stage holds is refused, naming the field.
    for flag, field in (("--policy.hidden_dim=64", "policy.hidden_dim"), ("--eval_episodes=4", "eval_episodes"),
                        ("--env.unseen_levels=5000:max", "env.unseen_levels"), ("--episodes_per_level=3", "episodes_per_level")):
        with pytest.raises(SystemExit, match=rf"cannot resume .*: --{field}=.* here but .* in its config.json"):
            run_experiment([*TINY, flag, f"--output_dir={out}"])
    with pytest.raises(SystemExit, match="--steps=4 is fewer than the 8"):
        run_experiment([*TINY, "--steps=4", f"--output_dir={out}"])
    assert not [p for p, t in stamps.items() if p.stat().st_mtime_ns != t]
    # More steps continue every run from its last checkpoint (its earlier checkpoints and evaluations stay).
    longer = run_experiment([*TINY, "--steps=12", f"--output_dir={out}"])
    for arm in longer["arms"].values():
        assert arm["curves"]["train_levels"]["steps"] == [4, 8, 12]
    log = (out / "runs" / "informed" / "seed0.train.log").read_text()
    assert "Resuming" in log or "resum" in log.lower()
    assert (out / "evals" / "informed" / "seed0" / "00000008.json").stat().st_mtime_ns == \
        stamps[out / "evals" / "informed" / "seed0" / "00000008.json"]


def test_presets_and_overrides() -> None:
    cfg = parse_args(["--preset=maze-quick", "--steps=7"])
    assert cfg.steps == 7 and cfg.env.train_levels == "0:100" and cfg.arms == ["informed", "blindfolded"]
    assert parse_args(["--preset=maze-100"]).arms == ["informed", "informed-ext", "blindfolded"]
    with pytest.raises(SystemExit, match="maze-quick"):
        parse_args(["--preset=nope"])
    policy = cfg.policy
    assert (policy.history, policy.hidden_dim, policy.optimizer_lr, policy.device) == (8, 256, 1e-3, "cpu")
    assert (policy.feature_norm, policy.image_downsample, policy.train_memory) == (True, 2, "window")
    assert parse_args(["--preset=peg-cpu"]).policy.hidden_dim == 128  # peg-cpu keeps the network it was measured with


def test_any_policy_field_reaches_lerobot_train_unnamed_by_the_experiment() -> None:
    """The experiment nests the policy's own config: an option it never names is passed on as set, and only
    what differs from the policy's defaults (plus device and push_to_hub) is."""
    from lerobot_blindfold.experiments.run import policy_flags

    cfg = parse_args(["--preset=maze-tiny", "--policy.gru_layers=2", "--policy.discrete_action_selection=argmax",
                      "--policy.lr_decay_steps=[10,20]"])
    flags = policy_flags(cfg.policy)
    for flag in ("--policy.gru_layers=2", "--policy.discrete_action_selection=argmax",
                 "--policy.lr_decay_steps=[10,20]", "--policy.history=4", "--policy.device=cpu",
                 "--policy.push_to_hub=false"):
        assert flag in flags, flags
    assert not any(f.startswith(("--policy.rollout_memory=", "--policy.min_log_std=")) for f in flags)  # defaults
    with pytest.raises(SystemExit, match=r"history=0 must be a positive integer"):
        parse_args(["--preset=maze-tiny", "--policy.history=0"])  # the policy's own check, before anything runs


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--env.train_levels=0:300", "--env.unseen_levels=250:max"], "overlap"),
        (["--arms=[informed,peeking]"], "unknown arm 'peeking'"),
        (["--arms=[informed-ext]"], "add 'blindfolded'"),
        (["--env.type=aloha"], r"^error: --env.type='aloha' is not a game the experiment can run; choose one of "
                               r"\['blindfold_heist', 'blindfold_maze', 'blindfold_peg'(, '\w+')*\]$"),  # + a test's games
        # The flags of the experiment before its env was LeRobot's: the flag to write instead.
        (["--game=peg"], r"^error: --game=peg is now --env.type=blindfold_peg "),
        (["--train_levels=0:10"], r"^error: --train_levels=0:10 is now --env.train_levels=0:10 "),
        (["--peg_max_steps=50"], r"^error: --peg_max_steps=50 is now --env.max_steps=50 "),
    ],
)
def test_bad_settings_raise_clear_errors(argv, message) -> None:
    with pytest.raises(SystemExit, match=message):
        parse_args(["--preset=maze-tiny", *argv])


def test_the_env_is_lerobots_env_config() -> None:
    """--env is LeRobot's env choice: its fields as --env.<field>, its own checks; another --env.type than the
    preset's starts from that env's defaults (the preset's --env.* flags were for its own)."""
    cfg = parse_args(["--preset=maze-quick", "--env.unseen_levels=5000:max"])
    assert cfg.env == BlindfoldMazeEnv(train_levels="0:100", unseen_levels="5000:max") and cfg.facts.name == "maze"
    assert parse_args(["--preset=maze-quick", "--env.type=blindfold_maze"]).env.train_levels == "0:100"
    heist = parse_args(["--preset=maze-quick", "--env.type=blindfold_heist"])
    assert heist.env == BlindfoldHeistEnv() and heist.suites == ("train_levels", "unseen_levels")
    peg = parse_args(["--preset=maze-tiny", "--env.type=blindfold_peg", "--env.train_shapes=square",
                      "--env.max_steps=40"])
    assert (peg.env.train_shape_list, peg.env.max_steps, peg.baselines) == (("square",), 40, ["random"])
    with pytest.raises(SystemExit, match=r"max_steps=0 must be >= 1"):  # the env config's own check, the only one
        parse_args(["--preset=peg-tiny", "--env.max_steps=0"])
    # Saved configs hold the env as JSON and read back to the same env config.
    for preset in ("maze-tiny", "peg-cpu", "heist-cpu"):
        cfg = parse_args([f"--preset={preset}"])
        saved = json.loads(json.dumps(encode_config(cfg)))
        assert saved["env"]["type"] == cfg.env.type and "features" not in saved["env"]
        assert env_from_config(saved) == cfg.env


def test_a_folder_written_before_the_env_was_nested_resumes(tmp_path) -> None:
    """config.json of an experiment folder from before --env (``game``, ``train_levels``, ...; this file is the one
    maze-tiny wrote at bcb1f9a) compares as the env it stood for: the same settings resume, a changed one is
    refused naming --env.<field>, and the report reads the old config."""
    legacy = json.loads((Path(__file__).parent / "data" / "maze_tiny_config_bcb1f9a.json").read_text())
    assert legacy["game"] == "maze" and "env" not in legacy
    (tmp_path / "config.json").write_text(json.dumps(legacy))
    cfg = parse_args(["--preset=maze-tiny"])
    check_resume(tmp_path, encode_config(cfg))  # nothing refused
    now = json.loads(json.dumps(encode_config(cfg)))
    now.pop("forecast")  # a launch setting (resumable), which a config written before it cannot hold
    assert "window_run" not in legacy["policy"]  # a policy field added since: at its default, what it did then
    assert env_from_config(legacy) == cfg.env and upgrade_config(legacy) == now
    with pytest.raises(ValueError, match=r"--env.train_levels='0:6' here but '0:12' in its config.json"):
        check_resume(tmp_path, encode_config(parse_args(["--preset=maze-tiny", "--env.train_levels=0:6"])))


@pytest.mark.slow
def test_tiny_peg_experiment_end_to_end(tmp_path, capsys) -> None:
    """peg-tiny with the encoder pretrained: both peg experts record, the stage learns the ResNet-10 trunk from
    exploration frames of the training shape, lerobot-train fits the camera+state GRU with its mixture head over
    that trunk frozen (its cached features), and the evaluation reports success per shape on the training and
    the unseen shapes."""
    out = tmp_path / "peg"
    run_experiment(["--preset=peg-tiny", f"--output_dir={out}", "--pretrain.enabled=true",
                    "--pretrain.episodes_per_shape=2", "--pretrain.episode_steps=4", "--pretrain.steps=3"])
    note = "peg-tiny is a pipeline check: it runs every stage on tiny data for a few training steps, so its scores"
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith(f"note: {note}")  # said last on the console
    saved = json.loads((out / "results.json").read_text())
    assert saved["suites"] == ["train_shapes", "unseen_shapes"]
    informed, blind = saved["arms"]["informed"], saved["arms"]["blindfolded"]
    assert informed["demonstrations"] == blind["demonstrations"] == 2  # one shape x 2 demonstrations
    assert informed["demo_success"] == blind["demo_success"] == 1.0
    # Feeling for the yaw takes longer than reading it (the paper's Table 1).
    assert blind["exploration"]["steps"][0] > informed["exploration"]["steps"][0]
    assert all(0.0 < arm["exploration"]["coverage"][0] < 1.0 for arm in (informed, blind))
    meta = json.loads((out / "data" / "blindfolded" / "meta" / "blindfold.json").read_text())
    assert meta["blindfold"]["type"] == "hole_mask" and meta["expert"]["type"] == "blindfolded"
    info = json.loads((out / "data" / "blindfolded" / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.wrist_1"]["shape"] == [64, 64, 3]
    policy = json.loads((out / "runs" / "blindfolded" / "seed0" / "checkpoints" / "last" / "pretrained_model"
                         / "config.json").read_text())
    assert policy["type"] == "blindfolded_bc" and policy["image_encoder"] == "resnet10"
    assert policy["action_head"] == "gmm" and policy["freeze_image_encoder"] and policy["cache_frozen_features"]
    for arm in (informed, blind):
        assert arm["final_per_shape"] == {"train_shapes": {"square": pytest.approx(arm["final_scores"]
                                          ["train_shapes"][0] / 100)}, "unseen_shapes": {"circle": pytest.approx(
                                          arm["final_scores"]["unseen_shapes"][0] / 100)}}
        for suite in saved["suites"]:
            assert len(arm["final_episode_successes"][suite]) == 2  # 1 seed x 2 attempts x 1 shape
    table = (out / "results.md").read_text()
    assert "train shapes square; unseen shapes circle" in table and "| arm | square | circle* |" in table
    assert f"**{note}" in table.split("\n| arm |")[0]  # and in the table's caption
    # The runs' trunk is the pretrained one, unchanged, and sees a frame as the stage did: through LeRobot's own
    # preprocessor (ImageNet statistics) and the policy's pooling, the same features.
    checkpoint = out / "runs" / "blindfolded" / "seed0" / "checkpoints" / "last" / "pretrained_model"
    _the_trunk_is_the_pretrained_one(out, checkpoint)
    # The checkpoint trained on cached features also runs under LeRobot's own `lerobot-eval` (live frames).
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "WANDB_MODE": "disabled"}
    proc = subprocess.run([
        str(Path(sys.executable).with_name("lerobot-eval")), f"--policy.path={checkpoint}", "--policy.device=cpu",
        "--env.type=blindfold_peg", "--env.max_steps=4", "--env.image_size=64", "--env.train_shapes=square",
        "--env.unseen_shapes=circle", "--eval.n_episodes=1", "--eval.batch_size=1", "--eval.use_async_envs=false",
        f"--output_dir={tmp_path / 'eval'}"], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    groups = json.loads((tmp_path / "eval" / "eval_info.json").read_text())["per_group"]
    assert set(groups) == {"train_shapes", "unseen_shapes"} and all(g["n_episodes"] == 1 for g in groups.values())


def _the_trunk_is_the_pretrained_one(out: Path, checkpoint: Path) -> None:
    import torch
    from lerobot.policies.factory import make_pre_post_processors
    from safetensors.torch import load_file

    from lerobot_blindfold.experiments.pretrain import frames_in
    from lerobot_blindfold.policies.blindfolded_bc.encoders import make_resnet10
    from lerobot_blindfold.policies.blindfolded_bc.modeling_blindfolded_bc import BlindfoldedBCPolicy

    (folder,) = (out / "encoder").glob("*/")
    assert json.loads((folder / "encoder.json").read_text())["shapes"] == ["square"]  # the training shape only
    pretrained = load_file(str(folder / "resnet10.safetensors"))
    policy = BlindfoldedBCPolicy.from_pretrained(checkpoint).eval()
    trunk = policy.model.image_encoder.backbone.state_dict()
    assert set(pretrained) == set(trunk) and all(torch.equal(pretrained[k], trunk[k]) for k in pretrained)
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    frames = np.load(folder / "frames.npz")["frames"][:3, 0]  # wrist_1, three steps
    batch = {"observation.images.wrist_1": torch.as_tensor(frames).permute(0, 3, 1, 2).float() / 255,
             "observation.images.wrist_2": torch.as_tensor(frames).permute(0, 3, 1, 2).float() / 255,
             "observation.state": torch.zeros(3, 19)}
    seen = pre(batch)["observation.images.wrist_1"]
    stage = make_resnet10()
    stage.fc = torch.nn.Identity()
    stage.load_state_dict(pretrained)
    with torch.no_grad():
        ours = policy.model.image_encoder.trunk(policy.model._frames_in(seen))
        theirs = stage.eval()(frames_in(frames, policy.config.image_downsample))
    torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-5)


def test_peg_arms_and_presets() -> None:
    assert parse_arm("noise@170", BlindfoldPegEnv.facts) == ArmConfig("noise@170", "blindfolded", HoleMaskConfig(170))
    noise = parse_args(["--preset=peg-noise"])
    assert noise.facts.name == "peg" and noise.suites == ("train_shapes", "unseen_shapes")
    assert [a.noise for a in noise.arm_specs] == [None, 100, 170, 200]
    for k in (2, 3, 4, 5):
        cfg = parse_args([f"--preset=peg-k{k}"])
        assert len(cfg.env.train_shape_list) == k and cfg.env.unseen_shapes == "rest"
    for argv, message in [
        (["--preset=peg-tiny", "--arms=[blindfolded@0.1]"], r"sets the radius of peg's blindfold \(hole_mask\), "
         r"which has none; valid for peg: informed, informed-ext, blindfolded, noise@<P>$"),
        (["--preset=maze-quick", "--arms=[noise@100]"], "sets the max_noise of maze's blindfold"),
        (["--preset=peg-tiny", "--env.unseen_shapes=square,star"], r"overlap in \['square'\]"),
        (["--preset=peg-tiny", "--arms=[noise@300]"], r"max_noise=300 must be in \[0, 255\]"),
        (["--preset=peg-tiny", "--arms=[noise@1.5]"], "'1.5' after '@' is not an integer"),
        (["--preset=peg-tiny", "--baselines=[random-moves]"], r"'random-moves' does not fit peg; choose from \['random'\]"),
    ]:
        with pytest.raises(SystemExit, match=message):
            parse_args(argv)


def test_arm_short_forms_are_configs() -> None:
    """A short form is sugar for an ArmConfig: the game's own blindfold (its env config's facts) with a field set."""
    maze = BlindfoldMazeEnv.facts
    assert parse_arm("blindfolded@0.1", maze) == ArmConfig("blindfolded@0.1", "blindfolded", LocalViewConfig(0.1))
    assert parse_arm("informed", maze) == ArmConfig("informed", "informed", NoBlindfoldConfig())
    assert parse_arm("blindfolded", maze).blindfold_for(maze) == LocalViewConfig(1 / 8)
    assert parse_arm("blindfolded", BlindfoldPegEnv.facts).blindfold_for(BlindfoldPegEnv.facts) == HoleMaskConfig()
    with pytest.raises(ValueError, match="must be a finite number > 0"):  # the blindfold's own check, the only one
        parse_arm("blindfolded@-1", maze)


def test_an_arm_holds_any_registered_blindfold() -> None:
    """--arms takes mappings beside the short forms; short forms stay strings in the encoded config (a folder
    written before arms were configs resumes), mappings are ArmConfigs; a bad one is refused in one line."""
    import draccus

    cfg = parse_args(["--preset=maze-tiny", "--arms=[informed,{name: wide, blindfold: {type: local_view, radius: 0.3}},"
                      "{name: noisy, expert: informed, blindfold: {type: noise, max_noise: 50}}]"])
    assert [a.name for a in cfg.arm_specs] == ["informed", "wide", "noisy"]
    assert cfg.arm_specs[1].blindfold == LocalViewConfig(0.3) and cfg.arm_specs[1].radius == 0.3
    assert cfg.arm_specs[2].expert == "informed" and cfg.arm_specs[2].noise == 50
    assert draccus.encode(cfg)["arms"][0] == "informed"
    assert draccus.encode(cfg)["arms"][1] == {"name": "wide", "expert": "blindfolded", "extended": False,
                                              "blindfold": {"type": "local_view", "radius": 0.3}, "player": None}
    for arms, message in [
        ("[{name: a, blindfold: {type: nope}}]", r"^error: arm 'a': blindfold type 'nope' is not valid; choose one of "
                                                 r"\[.*'local_view'.*\]"),
        ("[{name: a, blindfold: {type: local_view, radius: -2}}]", "radius=-2.0 must be a finite number > 0"),
        ("[{name: a, blindfold: {type: hole_mask}}]", "^error: arm 'a': hole_mask is for the peg insertion env"),
        ("[{name: a, expert: wizard}]", r"^error: arm 'a': expert 'wizard' is not valid; choose one of \["),
        ("[peeking]", "^error: unknown arm 'peeking'; valid for maze: informed, informed-ext, blindfolded, "
                      "blindfolded@<radius>"),
    ]:
        with pytest.raises(SystemExit, match=message):
            parse_args(["--preset=maze-tiny", f"--arms={arms}"])


def test_levels_of_baselines_and_clones_are_the_same(tmp_path) -> None:
    """A baseline evaluation and a clone evaluation with the same seed play the same level sequence."""
    from lerobot_blindfold.envs.configs import BlindfoldMazeEnv
    from lerobot_blindfold.experiments.rollout import eval_policy_compact

    env_cfg = BlindfoldMazeEnv(train_levels="0:100", unseen_levels="1000:max")
    seen = []
    envs = env_cfg.create_envs(n_envs=3)
    env = envs["train_levels"][0]
    reset = env.reset

    def spy(**kw):
        obs, info = reset(**kw)
        seen.append(info["level_seed"].tolist())
        return obs, info

    env.reset = spy
    from lerobot_blindfold.experiments.evaluate import RandomPolicy

    for kind in ("random", "random-moves"):
        eval_policy_compact(env, RandomPolicy(kind, env_cfg, env.single_action_space, 0), *(lambda x: x,) * 4,
                            n_episodes=6, start_seed=1000)
    assert seen[:2] == seen[2:] == [[0, 1, 2], [3, 4, 5]]  # 1000 % 100 = 0: levels 0..5 for every policy


def test_epochs_to_steps_and_checkpoint_selection() -> None:
    from lerobot_blindfold.experiments.report import select_checkpoint
    from lerobot_blindfold.experiments.run import epochs_to_steps

    assert epochs_to_steps(40, 5600, 16) == 14000
    assert epochs_to_steps(0.5, 100, 16) == 4  # ceil(50 / 16)
    assert epochs_to_steps(1e-9, 100, 16) == 1
    with pytest.raises(ValueError, match="epochs=0"):
        ExperimentConfig(epochs=0)
    kind = BlindfoldMazeEnv.facts.score

    def ev(train, unseen):
        return {"train_levels": {"score": train}, "unseen_levels": {"score": unseen}}

    # The unseen score never picks: step 200 is best unseen, step 300 best on training levels.
    per_step = {100: ev(4.0, 1.0), 200: ev(5.0, 9.0), 300: ev(7.0, 2.0), 400: ev(7.0, 0.0)}
    assert select_checkpoint(per_step, "train_levels", kind) == 400  # ties: the later checkpoint

    class Exploding(dict):
        def __getitem__(self, key):
            if key == "unseen_levels":
                raise AssertionError("selection read an unseen score")
            return super().__getitem__(key)

    guarded = {s: Exploding(v) for s, v in per_step.items()}
    assert select_checkpoint(guarded, "train_levels", kind) == 400


def test_plateau_stop_reads_the_training_suite_only() -> None:
    from lerobot_blindfold.experiments.run import plateaued

    kind = BlindfoldMazeEnv.facts.score

    class TrainOnly(dict):
        def __getitem__(self, key):
            if key == "unseen_levels":
                raise AssertionError("the stop read an unseen score")
            return super().__getitem__(key)

    def runs(*train):
        return {100 * (i + 1): TrainOnly(train_levels={"score": s}) for i, s in enumerate(train)}

    assert plateaued(runs(4.0, 6.0), "train_levels", kind, 1) is None  # still improving
    assert "maximum" in plateaued(runs(4.0, 10.0), "train_levels", kind, 5)
    assert "for the last 1" in plateaued(runs(4.0, 7.0, 7.0), "train_levels", kind, 1)  # a tie is no gain
    assert plateaued(runs(4.0, 7.0, 6.0), "train_levels", kind, 2) is None  # patience 2: one more chance
    assert "for the last 2" in plateaued(runs(4.0, 7.0, 6.0, 7.0), "train_levels", kind, 2)


def test_a_plateaued_run_stops_and_its_stop_is_kept(tmp_path, monkeypatch) -> None:
    from lerobot_blindfold.experiments.run import Experiment

    cfg = parse_args(["--preset=maze-tiny", f"--output_dir={tmp_path}", "--steps=500", "--eval_points=5",
                      "--stop_patience=1"])
    exp = Experiment(cfg)
    trained: list[int] = []
    scores = {100: 4.0, 200: 8.0, 300: 8.0, 400: 9.0, 500: 9.5}  # flat from 200 to 300: stop after 300

    def train(arm, seed, dataset, until=None):
        trained.append(until)
        return exp.run_dir(arm, seed)

    def evaluate_run(arm, seed, run):
        return {s: {"train_levels": {"score": scores[s]}} for s in trained}

    monkeypatch.setattr(exp, "train", train)
    monkeypatch.setattr(exp, "evaluate_run", evaluate_run)
    monkeypatch.setattr(exp, "steps", lambda dataset: 500)
    arm = cfg.arm_specs[0]
    exp.run_dir(arm, 0).mkdir(parents=True)
    exp.train_until_plateau(arm, 0, tmp_path)
    assert trained == [100, 200, 300]
    assert json.loads((exp.run_dir(arm, 0) / "early_stop.json").read_text())["step"] == 300
    exp.train_until_plateau(arm, 0, tmp_path)  # a rerun keeps the stop
    assert trained == [100, 200, 300]
    with pytest.raises(ValueError, match="stop_patience=0"):
        ExperimentConfig(stop_patience=0)


def test_comparison_statistics() -> None:
    c = compare([True] * 20 + [False] * 80, [True] * 60 + [False] * 40)
    assert np.isclose(c.diff, 4.0) and c.ci95[0] > 0 and c.p_value < 1e-6
    same = compare([True, False] * 50, [False, True] * 50)
    assert same.diff == 0 and same.p_value == 1.0


@pytest.mark.parametrize(("key", "values"), [("radius", [1.5, 0.25, 0.08]), ("noise", [100, 170, 200])])
def test_blindfold_strength_plot(tmp_path, key, values) -> None:
    from lerobot_blindfold.experiments.report import plot_sweep
    from lerobot_blindfold.experiments.results import ArmResult, Results, TrainingCurve

    unseen = "unseen_shapes" if key == "noise" else "unseen_levels"

    def arm(value, score, steps, success):
        return ArmResult(expert="blindfolded", radius=value if key == "radius" else None,
                         noise=value if key == "noise" else None, dataset="", demonstrations=1, demo_success=success,
                         exploration={"steps": (steps, 5.0)}, train_steps=1, final_step=1, selected_steps=[1],
                         final_scores={}, final={unseen: (score, 0.4)}, last={}, final_episode_successes={},
                         final_per_shape={}, curves={}, training=TrainingCurve(), frames=1, curve_epochs=[])

    arms = {"informed": arm(None, 3.0, 14.0, 1.0)}
    arms.update({f"arm{i}": arm(v, 4.0 + i, 20.0 + 10 * i, 1.0 - 0.1 * i) for i, v in enumerate(values)})
    results = Results(preset="t", output_dir="", config={"game": "peg" if key == "noise" else "maze"},
                      suites=["train", unseen], score=(BlindfoldPegEnv if key == "noise" else BlindfoldMazeEnv).facts.score, arms=arms,
                      baselines={}, best_baseline=None, unseen_comparisons={}, unseen_vs_best_baseline={},
                      timings_s={})
    plot_sweep(results, tmp_path / "sweep.png", key)
    with Image.open(tmp_path / "sweep.png") as im:
        assert im.size[0] > 400 and im.size[1] > 200


@pytest.mark.slow
def test_evaluation_policy_overrides(tiny_experiment, monkeypatch) -> None:
    """The same weights rolled out another way (``benchmarks/rollout_memory.py``): the override reaches the policy
    that is built; an unknown field is refused."""
    import lerobot.policies.factory as factory

    from lerobot_blindfold.envs.configs import BlindfoldMazeEnv
    from lerobot_blindfold.experiments.evaluate import evaluate_checkpoint

    out, _ = tiny_experiment
    ckpt = out / "runs" / "informed" / "seed0" / "checkpoints" / "last" / "pretrained_model"
    built = []
    original = factory.make_policy
    monkeypatch.setattr(factory, "make_policy", lambda cfg, **kw: built.append(cfg.rollout_memory) or original(cfg, **kw))
    env = BlindfoldMazeEnv(train_levels="0:6", unseen_levels="1000:max")
    suites = evaluate_checkpoint(ckpt, env, 2, 2, 1000, policy_overrides={"rollout_memory": "window"})
    assert built == ["window"] and suites["train_levels"]["n_episodes"] == 2
    with pytest.raises(ValueError, match="policy override 'no_such_field' is not a field of BlindfoldedBCConfig"):
        evaluate_checkpoint(ckpt, env, 2, 2, 1000, policy_overrides={"no_such_field": 1})


@pytest.mark.parametrize("steps,points", [(1397, 4), (300, 2), (6, 1), (5, 5), (1001, 3)])
def test_eval_points_checkpoints_exactly_the_last_at_the_final_step(tmp_path, steps, points) -> None:
    from lerobot_blindfold.experiments.run import Experiment

    exp = Experiment(parse_args(["--preset=maze-tiny", f"--output_dir={tmp_path}", f"--eval_points={points}"]))
    freq = exp.save_freq(steps)
    saved = {*range(freq, steps + 1, freq), steps}  # lerobot-train: every save_freq steps and at the end
    assert len(saved) == points and max(saved) == steps


def test_a_users_steps_beat_a_presets_epochs() -> None:
    assert parse_args(["--preset=maze-quick"]).epochs == 4
    cfg = parse_args(["--preset=maze-quick", "--steps=50"])
    assert (cfg.epochs, cfg.steps) == (None, 50)
    assert parse_args(["--preset=maze-quick", "--steps=50", "--epochs=2"]).epochs == 2


@pytest.mark.slow
def test_short_form_arms_and_their_explicit_configs_give_the_same_results(tiny_experiment, tmp_path, monkeypatch) -> None:
    """An arm's short form is only sugar: with its arms written as explicit ArmConfigs (the game's blindfold named
    in full) the tiny experiment records with the same recorder settings (expert, blindfold, episodes, seed) and
    trains with the same lerobot-train command as with `--arms=[informed,blindfolded]`; only the folder differs.
    Both stages are deterministic given those (the recorder's and the tiny experiment's own tests), so this is
    the same results without running the pipeline twice; the short forms stay strings in the folder's config."""
    from lerobot_blindfold.experiments import run as run_module

    out, short_results = tiny_experiment
    explicit_arms = ("--arms=[{name: informed, expert: informed, blindfold: {type: none}},"
                     "{name: blindfolded, expert: blindfolded, blindfold: {type: local_view}}]")
    commands: list[list[str]] = []
    monkeypatch.setattr(run_module, "run_child", lambda cmd, fh, env: commands.append(cmd) or 0)
    seen = {}
    for label, extra in (("short", []), ("explicit", [explicit_arms])):
        folder = tmp_path / label
        cfg = parse_args([*TINY, *extra, f"--output_dir={folder}"])
        exp = run_module.Experiment(cfg)
        arms = {a.name: a for a in cfg.arm_specs}
        records, trains = {}, {}
        for name, arm in arms.items():
            rec = draccus.encode(exp.record_config(arm, cfg.episodes_per_level))
            records[name] = json.dumps(rec, sort_keys=True).replace(str(folder), "<out>")
            exp.train(arm, 0, out / "data" / name)  # on the tiny experiment's own recording
            trains[name] = [f.replace(str(folder), "<out>") for f in commands.pop()]
        seen[label] = (records, trains)
        if label == "explicit":
            assert encode_config(cfg)["arms"][1] == {"name": "blindfolded", "expert": "blindfolded",
                                                     "extended": False, "player": None,
                                                     "blindfold": {"type": "local_view", "radius": None}}
    assert seen["explicit"] == seen["short"]
    assert set(seen["short"][0]) == {"informed", "blindfolded"}
    assert short_results["config"]["arms"] == ["informed", "blindfolded"]  # short forms stay strings: old folders resume
    assert json.loads((out / "data" / "blindfolded" / "meta" / "blindfold.json").read_text())["blindfold"]["type"] \
        == "local_view"


def test_cosine_schedule_anneals_each_run_over_its_own_steps_and_pins_them(tmp_path, monkeypatch) -> None:
    """--lr_schedule=cosine: each run's lerobot-train gets the anneal's length as its own step count (the arms'
    differ), and a resume that would train longer than the anneal is refused; a constant lr may go on."""
    from lerobot_blindfold.experiments import run as run_module

    cfg = parse_args(["--preset=maze-tiny", "--lr_schedule=cosine", f"--output_dir={tmp_path / 'exp'}"])
    exp = run_module.Experiment(cfg)
    commands: list[list[str]] = []
    monkeypatch.setattr(run_module, "run_child", lambda cmd, fh, env: commands.append(cmd) or 0)
    monkeypatch.setattr(exp, "steps", lambda dataset: {"short": 10, "long": 30}[dataset.name])
    for name in ("short", "long"):
        exp.train(run_module._arm(cfg, "informed"), 0, tmp_path / name)
    assert [[f for f in c if f.startswith("--policy.lr_cosine_steps=")] for c in commands] == \
        [["--policy.lr_cosine_steps=10"], ["--policy.lr_cosine_steps=30"]]
    assert not any(f.startswith("--policy.lr_cosine_steps=") for f in run_module.policy_flags(
        parse_args(["--preset=maze-tiny"]).policy))  # a constant lr sets nothing

    (tmp_path / "config.json").write_text(json.dumps(encode_config(cfg)))
    check_resume(tmp_path, encode_config(cfg))  # the same settings resume
    with pytest.raises(ValueError, match=r"--steps=60 here but 30 .* cosine lr schedule ends at their last step"):
        check_resume(tmp_path, encode_config(parse_args(["--preset=maze-tiny", "--lr_schedule=cosine",
                                                         "--steps=60"])))
    constant = parse_args(["--preset=maze-tiny"])
    (tmp_path / "config.json").write_text(json.dumps(encode_config(constant)))
    check_resume(tmp_path, encode_config(parse_args(["--preset=maze-tiny", "--steps=60"])))  # runs continue
    with pytest.raises(SystemExit, match=r"lr_schedule='linear' is not valid; choose one of \['constant', 'cosine'\]"):
        parse_args(["--preset=maze-tiny", "--lr_schedule=linear"])
