"""LeRobot's ``eval_policy`` for one vector env, minus the policy compute on envs whose episode has ended.

LeRobot 0.6.1's rollout runs the policy on the whole batch until its slowest episode ends: with 60 maze episodes
of which one times out at 500 steps, every finished env still costs a forward pass per step. This loop makes the
same calls in the same order (``env.reset(seed=[s, s+1, ...])`` per batch, ``preprocess_observation``, the env and
policy processors, ``select_action``, the postprocessors, ``env.step``) and scores episodes the same way (return =
rewards up to the episode's end, success = ``is_success`` at its end, the first ``n_episodes`` of the batches), but
after each step it drops finished envs from what the policy sees: ``policy.keep_envs(mask)`` keeps their recurrent
state rows. The env itself freezes finished envs (``freeze_finished`` / ``FreezeAfterEpisodeEnd``), so their
frozen actions are never read.

With ``discrete_action_selection="argmax"`` the episodes equal ``eval_policy``'s (tested); with sampling they are
draws from the same distribution (the random stream is consumed per active env), deterministic per seed.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import numpy as np
import torch
from lerobot.envs.utils import NEW_ROLLOUT_OPTION, preprocess_observation
from lerobot.utils.constants import ACTION


class RolloutPolicy(Protocol):
    def reset(self) -> None: ...

    def select_action(self, batch: dict[str, Any]) -> torch.Tensor: ...


def _rows(tree: Any, index: np.ndarray) -> Any:
    """The rows ``index`` of every array in a (nested) observation dict."""
    if isinstance(tree, dict):
        return {k: _rows(v, index) for k, v in tree.items()}
    return tree[index]


def _successes(info: dict[str, Any], n: int) -> np.ndarray:
    """``is_success`` per env as LeRobot's rollout reads it: from ``final_info`` when an episode ended."""
    source = info.get("final_info", info)
    return np.asarray(source.get("is_success", np.zeros(n, dtype=bool)), dtype=bool).reshape(n)


def eval_policy_compact(
    env: Any,
    policy: RolloutPolicy,
    env_preprocessor: Any,
    env_postprocessor: Any,
    preprocessor: Any,
    postprocessor: Any,
    n_episodes: int,
    start_seed: int,
    timings: dict[str, float] | None = None,
) -> dict[str, Any]:
    """Per-episode ``sum_rewards`` / ``successes`` and their aggregates, as ``eval_policy`` computes them.

    ``timings`` (optional) accumulates seconds per part: ``env`` (reset, step), ``processors`` (observation
    conversion, env/policy pre- and post-processors), ``policy`` (``select_action``), and ``policy_frames``."""
    t = timings if timings is not None else {}
    for key in ("env", "processors", "policy", "policy_frames"):
        t.setdefault(key, 0.0)
    b = env.num_envs
    can_drop = hasattr(policy, "keep_envs")
    max_steps = int(env.call("_max_episode_steps")[0])
    try:
        tasks = list(env.call("task_description"))
    except (AttributeError, NotImplementedError):
        tasks = [""] * b
    sum_rewards: list[float] = []
    successes: list[bool] = []
    t_start = time.perf_counter()
    for first in range(start_seed, start_seed + n_episodes, b):
        clock = time.perf_counter()
        policy.reset()
        obs, info = env.reset(seed=list(range(first, first + b)), options={NEW_ROLLOUT_OPTION: True})
        t["env"] += time.perf_counter() - clock
        active = np.arange(b)  # envs the policy still plays, in its batch order
        ret = np.zeros(b, dtype=np.float64)
        won = np.zeros(b, dtype=bool)
        full_action: np.ndarray | None = None
        for step in range(max_steps):
            clock = time.perf_counter()
            seen = obs if len(active) == b else _rows(obs, active)
            batch = preprocess_observation(seen)
            batch["task"] = [tasks[i] for i in active]
            batch = preprocessor(env_preprocessor(batch))
            mid = time.perf_counter()
            t["processors"] += mid - clock
            with torch.inference_mode():
                action = policy.select_action(batch)
            after = time.perf_counter()
            t["policy"] += after - mid
            t["policy_frames"] += len(active)
            action = env_postprocessor({ACTION: postprocessor(action)})[ACTION]
            action_np = action.to("cpu").numpy()
            if full_action is None:
                full_action = np.zeros((b, *action_np.shape[1:]), dtype=action_np.dtype)
            full_action[active] = action_np  # finished envs are frozen: their action is never used
            t["processors"] += time.perf_counter() - after
            clock = time.perf_counter()
            obs, reward, terminated, truncated, info = env.step(full_action)
            t["env"] += time.perf_counter() - clock
            ended = (np.asarray(terminated) | np.asarray(truncated))[active]
            ret[active] += np.asarray(reward, dtype=np.float64)[active]
            won[active] |= _successes(info, b)[active] & ended
            if step + 1 == max_steps or ended.all():
                break
            if ended.any() and can_drop:  # a policy without keep_envs plays the whole batch, as in LeRobot
                keep = ~ended
                policy.keep_envs(torch.from_numpy(keep))
                active = active[keep]
        sum_rewards.extend(ret.tolist())
        successes.extend(won.tolist())
    sum_rewards, successes = sum_rewards[:n_episodes], successes[:n_episodes]
    return {
        "sum_rewards": sum_rewards,
        "successes": successes,
        "avg_sum_reward": float(np.mean(sum_rewards)),
        "pc_success": float(np.mean(successes) * 100),
        "n_episodes": len(successes),
        "eval_s": time.perf_counter() - t_start,
    }
