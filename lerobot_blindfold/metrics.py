"""``lerobot-blindfold-metrics``: the paper's exploration table for recorded datasets.

Per dataset (one expert each): mean +- std of steps per episode, distinct trajectories per level (a
Procgen level, a peg shape; 1.00 where every demonstration of a level is a copy of one), coverage and
state-visitation entropy (bits).

* Maze and heist: coverage = distinct visited accessible cells / all accessible cells of the level, entropy of
  the visited-cell distribution. The agent's cells are recovered by replaying each episode's actions on its
  level, which the envs make exact (same level seed, same actions, same states).
* Peg (paper Tables 4 and 5): coverage = rotation about z travelled / 2 pi, entropy of a 20-bin histogram of
  the peg's yaw, both from the recorded TCP quaternions.

    lerobot-blindfold-metrics data/maze_informed data/maze_blindfolded
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_blindfold.folders import is_experiment
from lerobot_blindfold.peg.shapes import quat_yaw
from lerobot_blindfold.procgen.gym_env import ProcgenEnv
from lerobot_blindfold.record.journal import (
    JOURNAL_DIR,
    META_FILE,
    SNAPSHOT_DIR,
    check_consistent,
    discarded_attempts,
    os_error_line,
    read_meta,
)


def visitation(cells: list[tuple[int, int]], accessible: int) -> dict[str, float]:
    """Coverage and entropy (bits) of one episode's visited cells."""
    counts = np.array(list(Counter(cells).values()), dtype=np.float64)
    p = counts / counts.sum()
    return {"coverage": len(counts) / accessible, "entropy": float(-(p * np.log2(p)).sum())}


def replay_cells(env: ProcgenEnv, level: int, actions: np.ndarray) -> tuple[list, int]:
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


def _frames(root: Path, columns: list[str]) -> Any:
    """The data files' ``columns`` as one pandas frame; a file that cannot give them is named."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = []
    for path in sorted((root / "data").rglob("*.parquet")):
        try:
            tables.append(pq.read_table(path, columns=columns))
        except Exception as err:  # noqa: BLE001  (pyarrow raises several kinds for a torn or foreign file)
            raise ValueError(f"cannot read {root}: {path.relative_to(root)} is unreadable ({err})") from None
    return pa.concat_tables(tables).to_pandas()


def check_dataset(root: Path) -> dict[str, Any]:
    """The meta of the dataset at ``root`` once it passed the recorder's own checks (blindfold.json as recorded,
    parquet footers, row counts against info.json, one blindfold.json row per episode) and holds every episode
    its recording finished; a ValueError naming the damaged file or the missing step otherwise."""
    if not root.exists():
        raise FileNotFoundError(f"{root} does not exist; give the folder of a dataset lerobot-blindfold-record wrote")
    if not root.is_dir():
        raise NotADirectoryError(f"{root} is a file; give the folder of a dataset lerobot-blindfold-record wrote")
    if is_experiment(root):  # a common slip: the experiment's folder for one of its datasets
        inside = ", ".join(sorted(str(p.parent.parent) for p in root.glob(f"data/*/meta/{META_FILE}")))
        raise ValueError(f"{root} is an experiment's folder, not a dataset; its datasets: "
                         f"{inside or 'none yet (they go in its data/ folder)'}")
    meta = read_meta(root, action="read")
    if (root / SNAPSHOT_DIR).exists():
        raise ValueError(f"cannot read {root}: an append to it was interrupted ({SNAPSHOT_DIR}/ is there); rerun "
                         "its recording with --resume=true to roll it back and redo it")
    pending = sorted((root / JOURNAL_DIR).glob("*.npz"))
    if pending:
        raise ValueError(f"cannot read {root}: {len(pending)} finished episodes are in {JOURNAL_DIR}/ but not in "
                         "the dataset (its recording stopped or is running); rerun it with --resume=true to add them")
    check_consistent(root, len(meta["episodes"]), action="read")
    from lerobot_blindfold.envs.configs import facts_of, game_envs  # LeRobot's registry: loaded when a dataset is read

    if facts_of(meta["env"].get("type", "")) is None:
        raise ValueError(f"{root} holds a {meta['env'].get('game')!r} dataset; exploration metrics are for the "
                         f"games of registered env configs: {', '.join(game_envs())}")
    if not meta["episodes"]:
        raise ValueError(f"cannot read {root}: it holds no episodes")
    return meta


def peg_rows(root: Path, env_meta: dict[str, Any]) -> list[dict[str, Any]]:
    """Peg's exploration rows: the yaw travelled and its entropy, from the recorded TCP quaternions."""
    table = _frames(root, ["episode_index", "observation.state"])
    rows = []
    for ep, frame in table.groupby("episode_index", sort=True):
        state = np.stack(frame["observation.state"].to_numpy())
        rows.append({"episode_index": int(ep), "steps": len(state), **yaw_metrics(state[:, 3:7])})
    return rows


def dataset_metrics(root: Path) -> dict[str, Any]:
    """Metrics of every episode of a lerobot-blindfold dataset, and their summary (``check_dataset`` first)."""
    meta = check_dataset(root)
    env_meta = meta["env"]
    game = env_meta["game"]
    from lerobot_blindfold.envs.configs import facts_of

    module, name = facts_of(env_meta["type"]).exploration.split(":")  # the game's own rows (its env config's facts)
    rows = getattr(importlib.import_module(module), name)(root, env_meta)
    if len(rows) != len(meta["episodes"]):  # the counts agree, so the frames are labelled with other episodes
        raise ValueError(f"cannot read {root}: data/ holds {len(rows)} episodes but meta/info.json counts "
                         f"{len(meta['episodes'])}")
    summary = {
        key: (float(np.mean([r[key] for r in rows])), float(np.std([r[key] for r in rows])))
        for key in ("steps", "coverage", "entropy")
    }
    return {
        "root": str(root),
        "game": game,
        "expert": expert_label(meta["expert"]),
        "blindfold": meta["blindfold"]["type"],
        "episodes": len(rows),
        "success": _success_rate(root, meta),
        "distinct_per_level": float(np.mean(list(distinct_trajectories(root).values()))),
        "summary": summary,
        "per_episode": rows,
    }


def expert_label(expert: dict[str, Any]) -> str:
    """The expert's type, with its player where it is not the optimal one (``informed/humanlike``)."""
    player = expert.get("player", "optimal")
    return expert["type"] if player == "optimal" else f"{expert['type']}/{player}"


def distinct_trajectories(root: Path) -> dict[int, int]:
    """Distinct action sequences of each level (Procgen: its ``level_seed``; a game without one: its task, a
    peg shape): 1 where every demonstration of a level is a copy of one trajectory."""
    import pyarrow.parquet as pq

    first = next(iter(sorted((root / "data").rglob("*.parquet"))), None)
    names = pq.read_schema(first).names if first is not None else []
    level = "level_seed" if "level_seed" in names else "task_index"
    table = _frames(root, ["episode_index", level, "action"])
    per_level: dict[int, set[bytes]] = {}
    for _, frame in table.groupby("episode_index", sort=True):
        actions = frame["action"].to_numpy()
        if actions.dtype == object:  # vector actions (peg) come as one array per frame
            actions = np.stack(actions)
        per_level.setdefault(int(frame[level].iloc[0]), set()).add(np.ascontiguousarray(actions).tobytes())
    return {key: len(seqs) for key, seqs in per_level.items()}


def _success_rate(root: Path, meta: dict[str, Any]) -> float:
    """The expert's success over every attempt: kept episodes plus those ``keep_failed=false`` discarded."""

    attempts = [ep["success"] for ep in meta["episodes"]] + [False for _ in discarded_attempts(root)]
    return float(np.mean(attempts)) if attempts else float("nan")


def replay_rows(root: Path, env_meta: dict[str, Any]) -> list[dict[str, Any]]:
    """A Procgen game's exploration rows: each episode's actions replayed on its level (map coverage, entropy)."""
    from lerobot.envs.configs import EnvConfig

    env_cfg_cls = EnvConfig.get_choice_class(env_meta["type"])
    env_cls = env_cfg_cls.env_cls
    missing = [k for k in ("distribution_mode", "use_backgrounds") if k not in env_meta]
    if missing:
        raise ValueError(f"cannot read {root}: meta/blindfold.json's env has no {missing[0]!r}")
    env = env_cls(distribution_mode=env_meta["distribution_mode"], use_backgrounds=env_meta["use_backgrounds"])
    table = _frames(root, ["episode_index", "action", "level_seed"])
    rows = []
    for ep, frame in table.groupby("episode_index", sort=True):
        actions = frame["action"].to_numpy()
        if env_meta.get("action_set") == "reduced":
            actions = np.asarray(env_cfg_cls.facts.moves)[actions]
        cells, accessible = replay_cells(env, int(frame["level_seed"].iloc[0]), actions)
        rows.append({"episode_index": int(ep), "steps": len(actions), **visitation(cells, accessible)})
    return rows


def markdown_table(results: list[dict[str, Any]]) -> str:
    lines = [
        "| dataset | expert | blindfold | episodes | success | steps | distinct per level | coverage | entropy (bits) |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in results:
        s = r["summary"]
        lines.append(
            f"| {Path(r['root']).name} | {r['expert']} | {r['blindfold']} | {r['episodes']} | {r['success']:.0%} | "
            f"{s['steps'][0]:.1f} ± {s['steps'][1]:.1f} | {r['distinct_per_level']:.2f} | "
            f"{s['coverage'][0]:.3f} ± {s['coverage'][1]:.3f} | "
            f"{s['entropy'][0]:.2f} ± {s['entropy'][1]:.2f} |"
        )
    return "\n".join(lines)


def run(argv: list[str] | None = None) -> list[dict[str, Any]]:
    """Parse ``argv``, print the table, return the results. A damaged or incomplete dataset, or a --json that
    cannot be written, ends in one ``error:`` line naming it (SystemExit), before any table is printed."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("roots", nargs="+", type=Path, help="dataset directories written by lerobot-blindfold-record")
    ap.add_argument("--json", type=Path, default=None, help="also write the results (with per-episode rows) here")
    args = ap.parse_args(argv)
    try:
        if args.json is not None:
            folder = args.json.parent
            if args.json.is_dir() or not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
                what = "is a folder" if args.json.is_dir() else f"cannot be written ({folder} is no writable folder)"
                raise ValueError(f"--json={args.json} {what}; choose a file in an existing folder")
        for root in args.roots:  # every dataset checked before the first one is read at length
            check_dataset(root)
        results = [dataset_metrics(root) for root in args.roots]
        if args.json is not None:
            args.json.write_text(json.dumps(results, indent=1))
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    except OSError as err:  # ours carry their sentence (no meta/blindfold.json); the system's name their path
        raise SystemExit(f"error: {os_error_line(err)}") from None
    print(markdown_table(results))
    return results


def main() -> None:
    run()


if __name__ == "__main__":
    main()
