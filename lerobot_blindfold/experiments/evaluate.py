"""Evaluate a ``blindfolded_bc`` checkpoint on an env config's suites, by lerobot-eval's own code path.

The same calls ``lerobot-eval`` makes (``make_env``, ``make_policy``, ``make_pre_post_processors``,
``eval_policy_all``), minus its video rendering, so the scores are what ``lerobot-eval --policy.path=...``
reports; running in-process saves the CLI's start-up for the many checkpoints of an experiment.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch


def evaluate_checkpoint(
    checkpoint: Path, env_cfg: Any, n_episodes: int, batch_size: int, seed: int, device: str = "cpu"
) -> dict[str, Any]:
    """Per-suite score (mean return), success rate and per-episode successes of one checkpoint."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.envs.utils import close_envs
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import eval_policy_all
    from lerobot.utils.import_utils import register_third_party_plugins
    from lerobot.utils.random_utils import set_seed

    register_third_party_plugins()  # the policy and env plugins, as lerobot-eval's main() does
    set_seed(seed)
    policy_cfg = PreTrainedConfig.from_pretrained(checkpoint)
    policy_cfg.pretrained_path = Path(checkpoint)
    policy_cfg.device = device
    envs = make_env(env_cfg, n_envs=min(batch_size, n_episodes), use_async_envs=False)
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg)
    policy.eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=policy_cfg, pretrained_path=str(checkpoint),
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    with torch.no_grad():
        info = eval_policy_all(
            envs=envs, policy=policy, env_preprocessor=env_pre, env_postprocessor=env_post,
            preprocessor=preprocessor, postprocessor=postprocessor, n_episodes=n_episodes,
            max_episodes_rendered=0, start_seed=seed,
        )
    close_envs(envs)
    suites = {}
    for suite in envs:
        agg = info["per_group"][suite]
        per_task = [t for t in info.get("per_task", []) if t.get("task_group") == suite]
        successes = [bool(s) for t in per_task for s in t.get("metrics", {}).get("successes", [])]
        suites[suite] = {
            "score": float(agg["avg_sum_reward"]),
            "success": float(agg["pc_success"]) / 100.0,
            "n_episodes": int(agg.get("n_episodes", n_episodes)),
            "successes": successes,
        }
    return suites


def main(argv: list[str] | None = None) -> None:
    """One checkpoint in its own single-threaded process (the experiment runs several side by side)."""
    import argparse
    import json

    from lerobot_blindfold.envs.procgen_configs import BlindfoldHeistEnv, BlindfoldMazeEnv

    ap = argparse.ArgumentParser(description="Evaluate a blindfolded_bc checkpoint on train/unseen level suites")
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("out", type=Path, help="where to write the per-suite results (JSON)")
    ap.add_argument("--game", choices=["maze", "heist"], default="maze")
    ap.add_argument("--distribution-mode", default="easy")
    ap.add_argument("--train-levels", default="0:200")
    ap.add_argument("--unseen-levels", default="250:max")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--batch-size", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cls = BlindfoldMazeEnv if args.game == "maze" else BlindfoldHeistEnv
    env_cfg = cls(train_levels=args.train_levels, unseen_levels=args.unseen_levels,
                  distribution_mode=args.distribution_mode)
    result = evaluate_checkpoint(args.checkpoint, env_cfg, args.episodes, args.batch_size, args.seed, args.device)
    tmp = args.out.with_suffix(".tmp")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(args.out)


if __name__ == "__main__":
    main()
