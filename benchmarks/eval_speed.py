"""Evaluation throughput of a ``blindfolded_bc`` checkpoint on maze suites, and where the time goes.

Each row plays the same suites (``train_levels`` and ``unseen_levels``, ``--episodes`` each from the same seeds,
batch ``--batch``, one core) and counts episode frames (steps of episodes not yet ended: the evaluation's work) and
policy frames (observations ``select_action`` saw) per second of wall time, with the time split into env (reset/step), processors (observation conversion, env and policy processors), policy
(``select_action``) and the rest of the loop. Variants:

- ``lerobot``: LeRobot's ``eval_policy_all`` (the policy runs on every env until the batch's slowest ends);
- ``compact``: ``experiments.rollout.eval_policy_compact`` (finished envs leave the policy's batch);
- layout ``nchw`` / ``nhwc``: the policy's ``channels_last`` off / on.

``--reference-python`` measures another checkout (the parent commit's ``.venv/bin/python``) in the same run with
its own code (``lerobot`` loop, its defaults). ``--rss`` also runs the real ``lerobot-eval`` CLI (100 episodes,
batch 50, its default 10 videos) per checkout and reports its peak RSS.

    .venv/bin/python benchmarks/eval_speed.py --checkpoint outputs/experiments/maze-quick/runs/blindfolded/seed0/checkpoints/last/pretrained_model
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[1]
PARTS = ("env", "processors", "policy")


def _timed(fn: Any, key: str, t: dict[str, float]) -> Any:
    def wrapper(*a: Any, **kw: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            t[key] += time.perf_counter() - start

    return wrapper


def random_checkpoint(path: Path) -> Path:
    """A maze-quick-sized policy (IMPALA 8,16,16, GRU 128) with random weights: the same compute per frame."""
    from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature

    from lerobot_blindfold.policies.blindfolded_bc import BlindfoldedBCConfig, BlindfoldedBCPolicy

    cfg = BlindfoldedBCConfig(
        device="cpu", hidden_dim=128, impala_channels=[8, 16, 16], history=8, action_head="categorical",
        input_features={"observation.image": PolicyFeature(FeatureType.VISUAL, (3, 64, 64))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))},
        normalization_mapping={"VISUAL": NormalizationMode.IDENTITY, "ACTION": NormalizationMode.IDENTITY},
    )
    torch.manual_seed(0)
    BlindfoldedBCPolicy(cfg).save_pretrained(path)
    from lerobot.policies.factory import make_pre_post_processors

    pre, post = make_pre_post_processors(cfg)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return path


def measure(checkpoint: Path, loop: str, layout: str, args: argparse.Namespace) -> dict[str, Any]:
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import eval_policy_all
    from lerobot.utils.import_utils import register_third_party_plugins
    from lerobot.utils.random_utils import set_seed

    from lerobot_blindfold.envs.configs import BlindfoldMazeEnv

    register_third_party_plugins()
    set_seed(args.seed)
    env_cfg = BlindfoldMazeEnv(train_levels=args.train_levels, unseen_levels=args.unseen_levels)
    policy_cfg = PreTrainedConfig.from_pretrained(checkpoint)
    policy_cfg.pretrained_path = checkpoint
    if hasattr(policy_cfg, "channels_last"):
        policy_cfg.channels_last = layout == "nhwc"
    envs = make_env(env_cfg, n_envs=args.batch, use_async_envs=False)
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg)
    policy.eval()
    pre, post = make_pre_post_processors(policy_cfg=policy_cfg, pretrained_path=str(checkpoint))
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    t = dict.fromkeys(PARTS, 0.0)
    frames = [0]
    select = policy.select_action

    def counted(batch: dict, **kw: Any) -> torch.Tensor:
        frames[0] += int(batch["observation.image"].shape[0])
        return select(batch, **kw)

    policy.select_action = _timed(counted, "policy", t)
    procs = [_timed(p, "processors", t) for p in (env_pre, env_post, pre, post)]
    import lerobot.scripts.lerobot_eval as lerobot_eval

    lerobot_eval.preprocess_observation = _timed(lerobot_eval.preprocess_observation, "processors", t)
    played = [0]  # episode steps: per step, the envs whose episode had not ended (the evaluation's real work)

    def counting(env: Any) -> None:
        step, reset = env.step, env.reset
        running = {"mask": None}

        def counted_step(actions: Any) -> Any:
            out = step(actions)
            played[0] += int(running["mask"].sum())
            running["mask"] = running["mask"] & ~(out[2] | out[3])
            return out

        def counted_reset(**kw: Any) -> Any:
            out = reset(**kw)
            running["mask"] = torch.ones(env.num_envs, dtype=torch.bool).numpy()
            return out

        env.step, env.reset = _timed(counted_step, "env", t), _timed(counted_reset, "env", t)

    for tasks in envs.values():
        counting(tasks[0])
    successes = []
    start = time.perf_counter()
    with torch.no_grad():
        for suite, tasks in envs.items():
            if loop == "lerobot":
                info = eval_policy_all(envs={suite: tasks}, policy=policy, env_preprocessor=procs[0],
                                       env_postprocessor=procs[1], preprocessor=procs[2], postprocessor=procs[3],
                                       n_episodes=args.episodes, max_episodes_rendered=0, start_seed=args.seed)
                successes += info["per_task"][0]["metrics"]["successes"]
            else:
                from lerobot_blindfold.experiments import rollout

                rollout.preprocess_observation = lerobot_eval.preprocess_observation
                r = rollout.eval_policy_compact(tasks[0], policy, *procs, n_episodes=args.episodes,
                                                start_seed=args.seed)
                successes += r["successes"]
    wall = time.perf_counter() - start
    row = {"loop": loop, "layout": layout, "episodes": len(successes), "success": round(sum(successes) / len(successes), 3),
           "wall_s": round(wall, 1), "episode_frames": played[0], "episode_frames_per_s": round(played[0] / wall, 1),
           "policy_frames": frames[0], "policy_frames_per_s": round(frames[0] / wall, 1)}
    row.update({f"{k}_share": round(t[k] / wall, 3) for k in PARTS})
    row["loop_share"] = round(1 - sum(t.values()) / wall, 3)
    return row


def older_config(checkpoint: Path) -> Path:
    """A copy of the checkpoint whose config.json lacks fields added since the parent commit (so its code loads it;
    they only select code paths it does not have)."""
    import shutil

    copy = Path(tempfile.mkdtemp()) / "reference_checkpoint"
    shutil.copytree(checkpoint, copy)
    cfg = json.loads((copy / "config.json").read_text())
    cfg.pop("channels_last", None)
    (copy / "config.json").write_text(json.dumps(cfg, indent=1))
    return copy


def lerobot_eval_rss(python: Path, checkpoint: Path, args: argparse.Namespace) -> float:
    """Peak RSS (GB) of the real ``lerobot-eval`` on blindfold_maze: 100 episodes per suite, batch 50."""
    out = Path(tempfile.mkdtemp()) / "eval"
    cmd = [str(python.with_name("lerobot-eval")), f"--policy.path={checkpoint}", "--env.type=blindfold_maze",
           f"--env.train_levels={args.train_levels}", f"--env.unseen_levels={args.unseen_levels}",
           "--eval.n_episodes=100", "--eval.batch_size=50", f"--output_dir={out}", "--policy.device=cpu"]
    # A fresh wrapper whose only child is lerobot-eval, so the peak is that process's own.
    probe = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL, "
             "stderr=subprocess.DEVNULL); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    peak_kb = subprocess.run([sys.executable, "-c", probe, *cmd], check=True, capture_output=True, text=True,
                             env=env).stdout.split()[-1]
    return round(int(peak_kb) / 2**20, 2)


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, default=None, help="a pretrained_model dir (default: random weights)")
    p.add_argument("--episodes", type=int, default=60, help="per suite")
    p.add_argument("--batch", type=int, default=60)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--train-levels", default="0:100")
    p.add_argument("--unseen-levels", default="1000:max")
    p.add_argument("--variants", nargs="+", default=["lerobot:nchw", "lerobot:nhwc", "compact:nhwc"])
    p.add_argument("--reference-python", type=Path, default=None)
    p.add_argument("--rss", action="store_true", help="also the peak RSS of the real lerobot-eval CLI")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--label", default="this checkout", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    torch.set_num_threads(1)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    checkpoint = args.checkpoint or random_checkpoint(Path(tempfile.mkdtemp()) / "random_policy")
    rows = []
    if args.reference_python:
        out = Path(tempfile.mkdtemp()) / "ref.json"
        subprocess.run([str(args.reference_python), __file__, f"--checkpoint={older_config(checkpoint)}",
                        f"--episodes={args.episodes}", f"--batch={args.batch}", f"--seed={args.seed}",
                        f"--train-levels={args.train_levels}", f"--unseen-levels={args.unseen_levels}",
                        "--variants", "lerobot:nchw", *(["--rss"] if args.rss else []), f"--json={out}",
                        "--label=reference"], check=True)
        rows += json.loads(out.read_text())
    for variant in args.variants:
        loop, layout = variant.split(":")
        print(f"measuring {args.label} {variant} ...", flush=True)
        rows.append({"code": args.label, **measure(checkpoint, loop, layout, args)})
    if args.rss:
        rss = lerobot_eval_rss(Path(sys.executable), checkpoint, args)
        for row in rows:
            if row["code"] == args.label:
                row["lerobot_eval_peak_rss_gb"] = rss
    header = list(rows[-1])
    print("\n| " + " | ".join(header) + " |\n|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(str(row.get(h, "")) for h in header) + " |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main()
