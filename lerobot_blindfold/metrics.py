"""``lerobot-blindfold-metrics``: the paper's exploration table for recorded datasets.

Per dataset (one expert each): mean +- std of steps per episode, coverage and state-visitation entropy (bits).

* Maze and heist: coverage = distinct visited accessible cells / all accessible cells of the level, entropy of
  the visited-cell distribution. The agent's cells are recovered by replaying each episode's actions on its
  level, which the envs make exact (same level seed, same actions, same states).
* Peg (paper Tables 4 and 5): coverage = rotation about z travelled / 2 pi, entropy of a 20-bin histogram of
  the peg's yaw, both from the recorded TCP quaternions.

    lerobot-blindfold-metrics data/maze_informed data/maze_blindfolded
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_blindfold.peg.shapes import quat_yaw
from lerobot_blindfold.procgen.gym_env import REDUCED_ACTIONS, HeistEnv, MazeEnv
from lerobot_blindfold.record.journal import META_FILE, discarded_attempts


def visitation(cells: list[tuple[int, int]], accessible: int) -> dict[str, float]:
    """Coverage and entropy (bits) of one episode's visited cells."""
    counts = np.array(list(Counter(cells).values()), dtype=np.float64)
    p = counts / counts.sum()
    return {"coverage": len(counts) / accessible, "entropy": float(-(p * np.log2(p)).sum())}


def replay_cells(env: MazeEnv | HeistEnv, level: int, actions: np.ndarray) -> tuple[list, int]:
    """The agent's cell at every state of an episode (start included) and the level's accessible cells."""
    env.reset(options={"level_seed": int(level)})
    accessible = int((~env.walls()).sum())
    cells = [env.agent_cell()]
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        cells.append(env.agent_cell())
        if terminated or truncated:
            break
    return cells, accessible


YAW_BINS = 20  # the paper's histogram of rotation angles


def yaw_metrics(quats_wxyz: np.ndarray) -> dict[str, float]:
    """Peg exploration of one episode from its TCP quaternions (T, 4): yaw travelled / 2 pi, yaw entropy (bits)."""
    return yaw_exploration(quat_yaw(quats_wxyz))


def yaw_exploration(yaw: np.ndarray) -> dict[str, float]:
    """Peg exploration of one episode from its yaw angles (T,), rad: yaw travelled / 2 pi, yaw entropy (bits)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    steps = np.angle(np.exp(1j * np.diff(yaw)))  # wrapped to (-pi, pi]: a step never turns more than that
    counts, _ = np.histogram(yaw, bins=YAW_BINS, range=(-np.pi, np.pi))
    p = counts[counts > 0] / counts.sum()
    return {"coverage": float(np.abs(steps).sum() / (2 * np.pi)), "entropy": float(-(p * np.log2(p)).sum())}


def _peg_rows(root: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    table = pq.read_table(sorted((root / "data").rglob("*.parquet")),
                          columns=["episode_index", "observation.state"]).to_pandas()
    rows = []
    for ep, frame in table.groupby("episode_index", sort=True):
        state = np.stack(frame["observation.state"].to_numpy())
        rows.append({"episode_index": int(ep), "steps": len(state), **yaw_metrics(state[:, 3:7])})
    return rows


def dataset_metrics(root: Path) -> dict[str, Any]:
    """Metrics of every episode of a lerobot-blindfold dataset, and their summary."""
    meta = json.loads((root / "meta" / META_FILE).read_text())
    env_meta = meta["env"]
    game = env_meta["game"]
    if game not in ("maze", "heist", "peg"):
        raise ValueError(f"{root} holds a {game!r} dataset; exploration metrics are for maze, heist and peg")
    rows = _peg_rows(root) if game == "peg" else _game_rows(root, env_meta)
    summary = {
        key: (float(np.mean([r[key] for r in rows])), float(np.std([r[key] for r in rows])))
        for key in ("steps", "coverage", "entropy")
    }
    return {
        "root": str(root),
        "game": game,
        "expert": meta["expert"]["type"],
        "blindfold": meta["blindfold"]["type"],
        "episodes": len(rows),
        "success": _success_rate(root, meta),
        "summary": summary,
        "per_episode": rows,
    }


def _success_rate(root: Path, meta: dict[str, Any]) -> float:
    """The expert's success over every attempt: kept episodes plus those ``keep_failed=false`` discarded."""

    attempts = [ep["success"] for ep in meta["episodes"]] + [False for _ in discarded_attempts(root)]
    return float(np.mean(attempts)) if attempts else float("nan")


def _game_rows(root: Path, env_meta: dict[str, Any]) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    game = env_meta["game"]
    env_cls = MazeEnv if game == "maze" else HeistEnv
    env = env_cls(distribution_mode=env_meta["distribution_mode"], use_backgrounds=env_meta["use_backgrounds"])
    table = pq.read_table(sorted((root / "data").rglob("*.parquet")),
                          columns=["episode_index", "action", "level_seed"]).to_pandas()
    rows = []
    for ep, frame in table.groupby("episode_index", sort=True):
        actions = frame["action"].to_numpy()
        if env_meta.get("action_set") == "reduced":
            actions = np.asarray(REDUCED_ACTIONS[game])[actions]
        cells, accessible = replay_cells(env, int(frame["level_seed"].iloc[0]), actions)
        rows.append({"episode_index": int(ep), "steps": len(actions), **visitation(cells, accessible)})
    return rows


def markdown_table(results: list[dict[str, Any]]) -> str:
    lines = [
        "| dataset | expert | blindfold | episodes | success | steps | coverage | entropy (bits) |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in results:
        s = r["summary"]
        lines.append(
            f"| {Path(r['root']).name} | {r['expert']} | {r['blindfold']} | {r['episodes']} | {r['success']:.0%} | "
            f"{s['steps'][0]:.1f} ± {s['steps'][1]:.1f} | {s['coverage'][0]:.3f} ± {s['coverage'][1]:.3f} | "
            f"{s['entropy'][0]:.2f} ± {s['entropy'][1]:.2f} |"
        )
    return "\n".join(lines)


def run(argv: list[str] | None = None) -> list[dict[str, Any]]:
    """Parse ``argv``, print the table, return the results."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("roots", nargs="+", type=Path, help="dataset directories written by lerobot-blindfold-record")
    ap.add_argument("--json", type=Path, default=None, help="also write the results (with per-episode rows) here")
    args = ap.parse_args(argv)
    for root in args.roots:
        if not (root / "meta" / META_FILE).is_file():
            raise SystemExit(f"error: {root} is not a lerobot-blindfold dataset (no meta/{META_FILE})")
    results = [dataset_metrics(root) for root in args.roots]
    print(markdown_table(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return results


def main() -> None:
    run()


if __name__ == "__main__":
    main()
