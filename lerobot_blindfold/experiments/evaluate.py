"""Evaluate a ``blindfolded_bc`` checkpoint on an env config's suites, by lerobot-eval's own code path.

The same calls ``lerobot-eval`` makes (``make_env``, ``make_policy``, ``make_pre_post_processors``,
``eval_policy_all``), minus its video rendering, so the scores are what ``lerobot-eval --policy.path=...``
reports; running in-process saves the CLI's start-up for the many checkpoints of an experiment.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch


def suite_shapes(env_cfg: Any) -> dict[str, tuple[str, ...]]:
    """Peg suites' shapes in the order their episodes play them (empty for the games, whose suites are levels)."""
    if getattr(env_cfg, "type", None) != "blindfold_peg":
        return {}
    return {"train_shapes": env_cfg.train_shape_list, "unseen_shapes": env_cfg.unseen_shape_list}


def evaluate_checkpoint(
    checkpoint: Path, env_cfg: Any, n_episodes: int, batch_size: int, seed: int, device: str = "cpu"
) -> dict[str, Any]:
    """Per-suite score (mean return), success rate and per-episode successes of one checkpoint.

    For the peg env ``n_episodes`` counts per shape: a suite of k shapes plays k * n_episodes episodes (episode
    j plays shape (seed + j) % k, so each shape equally often) and also reports its success rate per shape.
    """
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
    shapes = suite_shapes(env_cfg)
    episodes = {suite: n_episodes * len(names) for suite, names in shapes.items()}  # peg; the games: n_episodes
    envs = make_env(env_cfg, n_envs=min(batch_size, max(episodes.values(), default=n_episodes)), use_async_envs=False)
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg)
    policy.eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=policy_cfg, pretrained_path=str(checkpoint),
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    suites = {}
    for suite, tasks in envs.items():  # one suite at a time: peg suites differ in length
        n = episodes.get(suite, n_episodes)
        with torch.no_grad():
            info = eval_policy_all(
                envs={suite: tasks}, policy=policy, env_preprocessor=env_pre, env_postprocessor=env_post,
                preprocessor=preprocessor, postprocessor=postprocessor, n_episodes=n,
                max_episodes_rendered=0, start_seed=seed,
            )
        agg = info["per_group"][suite]
        successes = [bool(s) for t in info.get("per_task", []) if t.get("task_group") == suite
                     for s in t.get("metrics", {}).get("successes", [])]
        suites[suite] = {
            "score": float(agg["avg_sum_reward"]),
            "success": float(agg["pc_success"]) / 100.0,
            "n_episodes": int(agg.get("n_episodes", n)),
            "successes": successes,
        }
        if shapes:  # episode j (reset seed seed + j) played shape (seed + j) % k
            names = shapes[suite]
            by_shape: dict[str, list[bool]] = {shape: [] for shape in names}
            for j, success in enumerate(successes):
                by_shape[names[(seed + j) % len(names)]].append(success)
            suites[suite]["per_shape"] = {shape: float(np.mean(v)) if v else 0.0 for shape, v in by_shape.items()}
    close_envs(envs)
    return suites


def main(argv: list[str] | None = None) -> None:
    """One checkpoint in its own single-threaded process (the experiment runs several side by side)."""
    import argparse
    import json

    from lerobot.envs.configs import EnvConfig

    import lerobot_blindfold.envs.configs  # noqa: F401  (registers the env types)

    ap = argparse.ArgumentParser(description="Evaluate a blindfolded_bc checkpoint on an env config's suites")
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("out", type=Path, help="where to write the per-suite results (JSON)")
    ap.add_argument("--env-json", required=True,
                    help='the env config as JSON, e.g. \'{"type": "blindfold_maze", "train_levels": "0:100"}\'')
    ap.add_argument("--episodes", type=int, default=50, help="per suite (peg: per shape)")
    ap.add_argument("--batch-size", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    fields = json.loads(args.env_json)
    env_type = fields.pop("type", None)
    choices = sorted(EnvConfig.get_known_choices())
    if env_type not in choices:
        raise SystemExit(f"error: env type {env_type!r} is not valid; choose one of {choices}")
    env_cfg = EnvConfig.get_choice_class(env_type)(**fields)
    result = evaluate_checkpoint(args.checkpoint, env_cfg, args.episodes, args.batch_size, args.seed, args.device)
    tmp = args.out.with_suffix(".tmp")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(args.out)


if __name__ == "__main__":
    main()
