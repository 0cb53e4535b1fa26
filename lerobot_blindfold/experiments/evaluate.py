"""Evaluate ``blindfolded_bc`` checkpoints, and the random baselines, on an env config's suites.

The same pieces ``lerobot-eval`` uses (``make_env``, ``make_policy``, ``make_pre_post_processors``, the env
processors) and, with ``loop="lerobot"``, its own ``eval_policy_all``; the default ``loop="compact"`` is
``rollout.eval_policy_compact``, the same episodes without policy compute on finished envs. Running in-process
saves the CLI's start-up; one process evaluates all the checkpoints it is given.

Baselines (``evaluate_baseline``) play the same suites, seeds and episodes with no policy: ``random`` draws
uniformly from the env's action space, ``random-moves`` from the expert's moves (maze 4, heist 8; for peg the
action box, the same as ``random``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from lerobot_blindfold.experiments.config import BASELINES, EVAL_LOOPS as LOOPS


def suite_shapes(env_cfg: Any) -> dict[str, tuple[str, ...]]:
    """Each suite's named tasks (peg's shapes) in the order its episodes play them, from the env config's
    ``suite_tasks()``; empty for an env whose suites are levels (no such method)."""
    suite_tasks = getattr(env_cfg, "suite_tasks", None)
    return suite_tasks() if suite_tasks is not None else {}


def _episodes(env_cfg: Any, n_episodes: int) -> dict[str, int]:
    """Episodes per suite: ``n_episodes`` for levels; ``n_episodes`` per task for suites of named tasks."""
    shapes = suite_shapes(env_cfg)
    if shapes:
        return {suite: n_episodes * len(names) for suite, names in shapes.items()}
    return {suite: n_episodes for suite in env_cfg.facts.suites}


def _suite_result(env_cfg: Any, suite: str, sum_rewards: list[float], successes: list[bool], seed: int) -> dict:
    out = {
        "score": float(np.mean(sum_rewards)),
        "success": float(np.mean(successes)),
        "n_episodes": len(successes),
        "successes": [bool(s) for s in successes],
        "sum_rewards": [float(r) for r in sum_rewards],
    }
    shapes = suite_shapes(env_cfg)
    if shapes:  # episode j (reset seed seed + j) played shape (seed + j) % k
        names = shapes[suite]
        by_shape: dict[str, list[bool]] = {shape: [] for shape in names}
        for j, success in enumerate(successes):
            by_shape[names[(seed + j) % len(names)]].append(success)
        out["per_shape"] = {shape: float(np.mean(v)) if v else 0.0 for shape, v in by_shape.items()}
    return out


def _run_suites(envs: dict, env_cfg: Any, policy: Any, processors: tuple, n_episodes: int, seed: int,
                loop: str, timings: dict[str, float] | None) -> dict[str, Any]:
    from lerobot.scripts.lerobot_eval import eval_policy_all

    from lerobot_blindfold.experiments.rollout import eval_policy_compact

    if loop not in LOOPS:
        raise ValueError(f"loop={loop!r} is not valid; choose one of {list(LOOPS)}")
    env_pre, env_post, pre, post = processors
    episodes = _episodes(env_cfg, n_episodes)
    suites = {}
    for suite, tasks in envs.items():  # one suite at a time: peg suites differ in length
        n = episodes[suite]
        with torch.no_grad():
            if loop == "compact":
                r = eval_policy_compact(tasks[0], policy, env_pre, env_post, pre, post, n, seed, timings)
                rewards, successes = r["sum_rewards"], r["successes"]
            else:
                info = eval_policy_all(
                    envs={suite: tasks}, policy=policy, env_preprocessor=env_pre, env_postprocessor=env_post,
                    preprocessor=pre, postprocessor=post, n_episodes=n, max_episodes_rendered=0, start_seed=seed,
                )
                metrics = [t["metrics"] for t in info["per_task"] if t.get("task_group") == suite][0]
                rewards, successes = metrics["sum_rewards"], metrics["successes"]
        suites[suite] = _suite_result(env_cfg, suite, rewards, successes, seed)
    return suites


def _make_envs(env_cfg: Any, n_episodes: int, batch_size: int) -> dict:
    from lerobot.envs.factory import make_env

    return make_env(env_cfg, n_envs=min(batch_size, max(_episodes(env_cfg, n_episodes).values())),
                    use_async_envs=False)


def evaluate_checkpoint(
    checkpoint: Path, env_cfg: Any, n_episodes: int, batch_size: int, seed: int, device: str = "cpu",
    loop: str = "compact", timings: dict[str, float] | None = None, envs: dict | None = None,
    policy_overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Per-suite score (mean return), success rate and per-episode results of one checkpoint.

    ``policy_overrides`` set fields of the checkpoint's policy config before the policy is built (e.g.
    ``{"rollout_memory": "window"}``: the same weights rolled out another way).
    For the peg env ``n_episodes`` counts per shape: a suite of k shapes plays k * n_episodes episodes (episode
    j plays shape (seed + j) % k, so each shape equally often) and also reports its success rate per shape.
    ``envs`` (from an earlier call with the same settings) saves building them again.
    """
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env_pre_post_processors
    from lerobot.envs.utils import close_envs
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins
    from lerobot.utils.random_utils import set_seed

    register_third_party_plugins()  # the policy and env plugins, as lerobot-eval's main() does
    set_seed(seed)
    policy_cfg = PreTrainedConfig.from_pretrained(checkpoint)
    policy_cfg.pretrained_path = Path(checkpoint)
    policy_cfg.device = device
    if getattr(policy_cfg, "resnet_pretrained_path", None):  # the checkpoint holds the trunk the file started it
        policy_cfg.resnet_pretrained_path = None  # from; a moved experiment folder no longer has that file there
    for name, value in (policy_overrides or {}).items():
        if not hasattr(policy_cfg, name):
            raise ValueError(f"policy override {name!r} is not a field of {type(policy_cfg).__name__}")
        setattr(policy_cfg, name, value)
    own_envs = envs is None
    envs = _make_envs(env_cfg, n_episodes, batch_size) if own_envs else envs
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg)
    policy.eval()
    pre, post = make_pre_post_processors(
        policy_cfg=policy_cfg, pretrained_path=str(checkpoint),
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    suites = _run_suites(envs, env_cfg, policy, (env_pre, env_post, pre, post), n_episodes, seed, loop, timings)
    if own_envs:
        close_envs(envs)
    return suites


class RandomPolicy:
    """A baseline for ``eval_policy_compact``: uniform actions, drawn from a seeded stream per active env."""

    def __init__(self, kind: str, env_cfg: Any, action_space: Any, seed: int) -> None:
        from gymnasium import spaces

        if kind not in BASELINES:
            raise ValueError(f"baseline {kind!r} is not valid; choose one of {list(BASELINES)}")
        self.rng = np.random.default_rng(seed)
        self.box = action_space if isinstance(action_space, spaces.Box) else None
        self.choices: np.ndarray | None = None
        if self.box is None:
            n = int(action_space.n)
            self.choices = np.arange(n)
            if kind == "random-moves":  # the expert's moves (its facts), in the env's action indices
                moves = env_cfg.facts.moves
                if moves is None:
                    raise ValueError(f"baseline 'random-moves' needs the expert's moves; {env_cfg.type}'s facts "
                                     "have none")
                reduced = getattr(env_cfg, "action_set", None) == "reduced"
                self.choices = np.arange(len(moves)) if reduced else np.asarray(moves)

    def reset(self) -> None:
        pass

    def keep_envs(self, keep: torch.Tensor) -> None:
        pass  # stateless

    def select_action(self, batch: dict[str, Any]) -> torch.Tensor:
        first = next(v for v in batch.values() if isinstance(v, torch.Tensor))
        n = int(first.shape[0])
        if self.box is not None:
            return torch.from_numpy(self.rng.uniform(self.box.low, self.box.high, (n, *self.box.shape)).astype(np.float32))
        return torch.from_numpy(self.rng.choice(self.choices, size=(n, 1)).astype(np.int64))


def evaluate_baseline(
    kind: str, env_cfg: Any, n_episodes: int, batch_size: int, seed: int, rng_seed: int,
    envs: dict | None = None,
) -> dict[str, Any]:
    """A random baseline's per-suite results on the episodes ``evaluate_checkpoint`` plays with ``seed``."""
    from lerobot.envs.utils import close_envs

    own_envs = envs is None
    envs = _make_envs(env_cfg, n_episodes, batch_size) if own_envs else envs
    env = next(iter(next(iter(envs.values())).values()))
    policy = RandomPolicy(kind, env_cfg, env.single_action_space, rng_seed)
    identity = (lambda x: x,) * 4
    suites = _run_suites(envs, env_cfg, policy, identity, n_episodes, seed, "compact", None)
    if own_envs:
        close_envs(envs)
    return suites


def main(argv: list[str] | None = None) -> None:
    """Checkpoints (or baselines) in one single-threaded process: ``CKPT OUT [CKPT OUT ...]``, where a CKPT of
    ``baseline:KIND:RNG_SEED`` is a random baseline. Each result is written atomically as it is done."""
    import argparse
    import importlib
    import json

    from lerobot.envs.configs import EnvConfig

    import lerobot_blindfold.envs.configs  # noqa: F401  (registers the env types)

    ap = argparse.ArgumentParser(description="Evaluate blindfolded_bc checkpoints on an env config's suites")
    ap.add_argument("pairs", nargs="+", help="CHECKPOINT OUT pairs (CHECKPOINT may be baseline:KIND:RNG_SEED)")
    ap.add_argument("--env-json", required=True,
                    help='the env config as JSON, e.g. \'{"type": "blindfold_maze", "train_levels": "0:100"}\'')
    ap.add_argument("--env-module", default=None,
                    help="a module to import first: the one that registers the env config's type (a user's game)")
    ap.add_argument("--episodes", type=int, default=50, help="per suite (peg: per shape)")
    ap.add_argument("--batch-size", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--loop", default="compact", choices=LOOPS)
    args = ap.parse_args(argv)
    if len(args.pairs) % 2:
        raise SystemExit(f"error: expected CHECKPOINT OUT pairs, got {len(args.pairs)} paths")
    torch.set_num_threads(args.threads)
    if args.env_module:
        importlib.import_module(args.env_module)
    fields = json.loads(args.env_json)
    env_type = fields.pop("type", None)
    choices = sorted(EnvConfig.get_known_choices())
    if env_type not in choices:
        raise SystemExit(f"error: env type {env_type!r} is not valid; choose one of {choices}")
    env_cfg = EnvConfig.get_choice_class(env_type)(**fields)
    envs = _make_envs(env_cfg, args.episodes, args.batch_size)
    for what, out in zip(args.pairs[::2], args.pairs[1::2], strict=True):
        if what.startswith("baseline:"):
            _, kind, rng_seed = what.split(":")
            result = evaluate_baseline(kind, env_cfg, args.episodes, args.batch_size, args.seed, int(rng_seed), envs)
        else:
            result = evaluate_checkpoint(Path(what), env_cfg, args.episodes, args.batch_size, args.seed,
                                         args.device, args.loop, envs=envs)
        out = Path(out)
        tmp = out.with_suffix(".tmp")
        tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(result, indent=1))
        tmp.replace(out)


if __name__ == "__main__":
    main()
