"""Record Procgen 0.10.7 maze/heist traces as compact ``.npz`` fixtures for the parity tests.

Runs INSIDE the oracle venv (numpy < 2, gym 0.26, ``procgen-mirror==0.10.7``); ``tests/oracle/build.py``
calls it. Usage: ``python record_traces.py record OUT_DIR [--only NAME ...]`` writes into OUT_DIR:

- ``levels_<name>.npz`` for each :data:`LEVEL_TRACES` entry: every level runs in its own env with
  ``num_levels=1, start_level=seed`` (so an episode that ends restarts the same level), playing fixed
  actions. Per level: the reset state from ``get_state()``; per step: reward, done (Procgen's ``first``),
  ``prev_level_complete``, the agent's float position, velocity, rotation and mirror flag, and the frame's
  16-byte blake2b; full frames for the first few steps. Frame index 0 is the reset frame, index t the
  observation after step t.
- ``vector_<game>_<mode>.npz``: the spec §6 golden vector run (its SHA-256 is asserted here).
- ``seed_streams.npz``: level seeds of a few vector envs over forced resets (spec §1.2, asserted here).
- ``manifest.json``, written last: file list, golden hashes and timings.

``python record_traces.py frame TRACE SEED STEP OUT.npy`` replays one level to fetch a frame the trace
only hashed (for pixel diffs in failure messages).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

warnings.filterwarnings("ignore")  # gym 0.26 prints an "unmaintained" banner on import
from procgen import ProcgenGym3Env  # noqa: E402

from state import ProcgenState, parse_state  # noqa: E402  (this directory is on sys.path)

WALL, SPACE, GOAL = 51, 100, 2
MAX_ENTITIES = 11  # heist: agent + 3 keys + 3 doors + gem + 3 key-display icons
HASH_BYTES = 16
# Spec §6: running SHA-256 (first 16 hex digits) of the golden vector run.
GOLDEN_VECTOR = {
    ("maze", "easy"): "3cd857a0cbfc9c8f",
    ("maze", "hard"): "db1f95079be8ebdf",
    ("heist", "easy"): "aa4a5332046e5270",
    ("heist", "hard"): "1cebe853a475027e",
}
VECTOR_SETUP = dict(num=8, num_levels=200, start_level=0, rand_seed=77, steps=600)
# Spec §1.2: rand_seed=1, num_levels=0 -> env 0 plays these seeds first, env 1 these.
GOLDEN_STREAM = {0: (1028862084, 1938847965), 1: (1350755646, 289088915)}
# (rand_seed, num_envs, num_levels, start_level) of the seed-stream records; 16 forced resets each.
SEED_STREAMS = ((1, 2, 0, 0), (77, 8, 200, 0), (12345, 4, 10, 1000), (4242, 3, 1, 50), (2**31 - 2, 2, 0, 7))
STREAM_RESETS = 16


@dataclass(frozen=True)
class LevelTrace:
    """One fixture of isolated levels: which game/options, how many levels, how long each plays."""

    name: str
    game: str
    mode: str
    levels: int  # random seeds; the main traces also play seeds 0, 1, 2 (the spec's golden levels)
    steps: int
    frame_steps: int  # full frames kept for indices 0 .. frame_steps - 1
    use_backgrounds: bool = True
    use_monochrome_assets: bool = False
    golden_seeds: bool = False
    rng_seed: int = 0  # seeds and actions come from RandomState(rng_seed)


LEVEL_TRACES = (
    # Maze: 520 steps pass the 500-step timeout, so every level ends (goal or timeout) and restarts.
    LevelTrace("maze_easy", "maze", "easy", 200, 520, 20, golden_seeds=True, rng_seed=101),
    LevelTrace("maze_hard", "maze", "hard", 200, 520, 20, golden_seeds=True, rng_seed=102),
    LevelTrace("heist_easy", "heist", "easy", 200, 400, 20, golden_seeds=True, rng_seed=201),
    LevelTrace("heist_hard", "heist", "hard", 200, 400, 20, golden_seeds=True, rng_seed=202),
    # Heist's timeout is 1000 steps: a few long levels cover it and the same-seed restart after it.
    LevelTrace("heist_easy_long", "heist", "easy", 12, 1100, 4, rng_seed=211),
    LevelTrace("heist_hard_long", "heist", "hard", 12, 1100, 4, rng_seed=212),
    LevelTrace("maze_easy_nobg", "maze", "easy", 24, 120, 10, use_backgrounds=False, rng_seed=111),
    LevelTrace("maze_hard_nobg", "maze", "hard", 24, 120, 10, use_backgrounds=False, rng_seed=112),
    LevelTrace("maze_easy_mono", "maze", "easy", 24, 120, 10, use_monochrome_assets=True, rng_seed=121),
    LevelTrace("maze_hard_mono", "maze", "hard", 24, 120, 10, use_monochrome_assets=True, rng_seed=122),
    LevelTrace("heist_easy_nobg", "heist", "easy", 24, 200, 10, use_backgrounds=False, rng_seed=231),
    LevelTrace("heist_hard_nobg", "heist", "hard", 24, 200, 10, use_backgrounds=False, rng_seed=232),
    LevelTrace("heist_easy_mono", "heist", "easy", 24, 200, 10, use_monochrome_assets=True, rng_seed=221),
    LevelTrace("heist_hard_mono", "heist", "hard", 24, 200, 10, use_monochrome_assets=True, rng_seed=222),
)
MOVES = np.array([0, 1, 2, 3, 5, 6, 7, 8])  # heist's eight directions


def frame_hash(frame: np.ndarray) -> bytes:
    """16-byte blake2b of one (64, 64, 3) uint8 frame's C-order bytes (the tests hash the same way)."""
    return hashlib.blake2b(np.ascontiguousarray(frame).tobytes(), digest_size=HASH_BYTES).digest()


def draw_seeds(rs: np.random.RandomState, n: int, golden: bool) -> np.ndarray:
    """``n`` distinct seeds in [0, 2^31 - 1), after 0, 1, 2 when ``golden``."""
    seeds = [0, 1, 2] if golden else []
    seen = set(seeds)
    while len(seeds) < n + (3 if golden else 0):
        s = int(rs.randint(0, 2**31 - 1))
        if s not in seen:
            seen.add(s)
            seeds.append(s)
    return np.array(seeds, dtype=np.int64)


def draw_actions(rs: np.random.RandomState, game: str, n_levels: int, steps: int) -> np.ndarray:
    """Maze: uniform over the 15 actions. Heist: persistent actions (switch with p=0.1, mostly moves)."""
    if game == "maze":
        return rs.randint(0, 15, size=(n_levels, steps)).astype(np.int8)
    acts = np.empty((n_levels, steps), dtype=np.int8)
    for i in range(n_levels):
        a = int(rs.choice(MOVES))
        for t in range(steps):
            if rs.rand() < 0.1:
                a = int(rs.randint(0, 15)) if rs.rand() < 0.2 else int(rs.choice(MOVES))
            acts[i, t] = a
    return acts


def make_env(game: str, mode: str, **kw: object) -> ProcgenGym3Env:
    return ProcgenGym3Env(env_name=game, distribution_mode=mode, num_threads=0, **kw)


def state_of(env: ProcgenGym3Env) -> ProcgenState:
    return parse_state(env.callmethod("get_state")[0])


def _agent_into(arr: dict[str, np.ndarray], i: int, k: int, st: ProcgenState) -> None:
    """Store the agent's position, velocity, rotation (heist) and mirror flag (maze) at frame index k."""
    a = st.agent
    arr["agent_xy"][i, k] = a["x"], a["y"]
    arr["agent_v"][i, k] = a["vx"], a["vy"]
    arr["agent_rot"][i, k] = a["rotation"]
    arr["agent_mirror"][i, k] = bool(a["is_reflected"])


def record_levels(cfg: LevelTrace, out: Path) -> dict[str, object]:
    """Play every level of ``cfg`` in its own ``num_levels=1`` env; write ``levels_<name>.npz``."""
    rs = np.random.RandomState(cfg.rng_seed)
    seeds = draw_seeds(rs, cfg.levels, cfg.golden_seeds)
    n, steps = len(seeds), cfg.steps
    actions = draw_actions(rs, cfg.game, n, steps)
    arr: dict[str, np.ndarray] = {
        "bg": np.zeros(n, np.int8), "bg_pct_x": np.zeros(n, np.float32),
        "maze_dim": np.full(n, -1, np.int8), "num_keys": np.full(n, -1, np.int8),
        "rng_draws": np.zeros(n, np.int32), "n_entities": np.zeros(n, np.int8),
        "ent_type": np.full((n, MAX_ENTITIES), -1, np.int8), "ent_theme": np.full((n, MAX_ENTITIES), -1, np.int8),
        "ent_xy": np.full((n, MAX_ENTITIES, 2), np.nan, np.float32),
        "ent_r": np.full((n, MAX_ENTITIES, 2), np.nan, np.float32),
        "reward": np.zeros((n, steps), np.float32), "done": np.zeros((n, steps), bool),
        "complete": np.zeros((n, steps), bool), "agent_xy": np.zeros((n, steps + 1, 2), np.float32),
        "agent_v": np.zeros((n, steps + 1, 2), np.float32), "agent_rot": np.zeros((n, steps + 1), np.float32),
        "agent_mirror": np.zeros((n, steps + 1), bool),
        "step_entities": np.zeros((n, steps), np.int8),
        "hashes": np.zeros((n, steps + 1, HASH_BYTES), np.uint8),
        "frames": np.zeros((n, cfg.frame_steps, 64, 64, 3), np.uint8),
    }  # fmt: skip
    grid: np.ndarray | None = None
    for i, seed in enumerate(seeds):
        env = make_env(
            cfg.game, cfg.mode, num=1, num_levels=1, start_level=int(seed), rand_seed=0,
            use_backgrounds=cfg.use_backgrounds, use_monochrome_assets=cfg.use_monochrome_assets,
        )  # fmt: skip
        s0 = state_of(env)
        if s0.ints["current_level_seed"] != seed or s0.ints["cur_time"] != 0:
            raise RuntimeError(f"{cfg.name}: env for seed {seed} starts on {s0.ints['current_level_seed']}")
        if grid is None:
            grid = np.zeros((n, s0.world_dim, s0.world_dim), np.uint8)  # codes 51 / 100 / 2 fit a byte
        grid[i] = s0.grid
        arr["bg"][i], arr["bg_pct_x"][i] = s0.background_index, s0.bg_pct_x
        arr["maze_dim"][i], arr["num_keys"][i] = s0.maze_dim, s0.num_keys
        arr["rng_draws"][i] = s0.level_rng.draws_since(int(seed))
        ents = s0.entities
        if len(ents) > MAX_ENTITIES:
            raise RuntimeError(f"{cfg.name}: seed {seed} has {len(ents)} entities > {MAX_ENTITIES}")
        k = len(ents)
        arr["n_entities"][i] = k
        arr["ent_type"][i, :k], arr["ent_theme"][i, :k] = ents["type"], ents["image_theme"]
        arr["ent_xy"][i, :k] = np.stack([ents["x"], ents["y"]], 1)
        arr["ent_r"][i, :k] = np.stack([ents["rx"], ents["ry"]], 1)
        _agent_into(arr, i, 0, s0)

        _, obs, _ = env.observe()
        frame = obs["rgb"][0]
        arr["hashes"][i, 0] = np.frombuffer(frame_hash(frame), np.uint8)
        if cfg.frame_steps:
            arr["frames"][i, 0] = frame
        for t in range(steps):
            env.act(np.array([actions[i, t]], dtype=np.int32))
            rew, obs, first = env.observe()
            st = state_of(env)
            info = env.get_info()[0]
            if info["level_seed"] != seed:
                raise RuntimeError(f"{cfg.name}: seed {seed} left its level for {info['level_seed']}")
            if bool(first[0]) != (st.ints["cur_time"] == 0):
                raise RuntimeError(f"{cfg.name}: seed {seed} step {t + 1}: first disagrees with cur_time")
            if first[0] and not np.array_equal(st.grid, s0.grid):
                raise RuntimeError(f"{cfg.name}: seed {seed} restarted on a different level")
            frame = obs["rgb"][0]
            arr["reward"][i, t], arr["done"][i, t] = rew[0], first[0]
            arr["complete"][i, t] = bool(first[0]) and info["prev_level_complete"] == 1
            _agent_into(arr, i, t + 1, st)
            arr["step_entities"][i, t] = len(st.entities)
            arr["hashes"][i, t + 1] = np.frombuffer(frame_hash(frame), np.uint8)
            if t + 1 < cfg.frame_steps:
                arr["frames"][i, t + 1] = frame
        env.close()
        del env
    assert grid is not None
    meta = {**asdict(cfg), "world_dim": grid.shape[1]}
    np.savez_compressed(
        out / f"levels_{cfg.name}.npz", meta=json.dumps(meta), seeds=seeds, actions=actions, grid=grid, **arr
    )
    return {
        "levels": n,
        "episodes_ended": int(arr["done"].sum()),
        "successes": int(arr["complete"].sum()),
        "timeouts": int((arr["done"] & ~arr["complete"]).sum()),
    }


def record_vector(game: str, mode: str, out: Path) -> str:
    """The spec §6 golden run; asserts its running SHA-256 and writes ``vector_<game>_<mode>.npz``."""
    num, steps = VECTOR_SETUP["num"], VECTOR_SETUP["steps"]
    env = make_env(
        game, mode, num=num, num_levels=VECTOR_SETUP["num_levels"],
        start_level=VECTOR_SETUP["start_level"], rand_seed=VECTOR_SETUP["rand_seed"],
    )  # fmt: skip
    rs = np.random.RandomState(0)
    actions = np.zeros((steps, num), np.int32)
    hashes = np.zeros((steps + 1, num, HASH_BYTES), np.uint8)
    rewards = np.zeros((steps, num), np.float32)
    firsts = np.zeros((steps, num), bool)
    complete = np.zeros((steps, num), bool)
    level_seeds = np.zeros((steps + 1, num), np.int64)
    _, obs, first0 = env.observe()
    if not first0.all():
        raise RuntimeError("the first observe() must report first=True")
    for j in range(num):
        hashes[0, j] = np.frombuffer(frame_hash(obs["rgb"][j]), np.uint8)
    level_seeds[0] = [d["level_seed"] for d in env.get_info()]
    running = hashlib.sha256()  # over act-then-observe steps only, as the spec's golden values are
    for t in range(steps):
        actions[t] = rs.randint(0, 15, size=num)
        env.act(actions[t])
        rew, obs, first = env.observe()
        running.update(obs["rgb"].tobytes())
        running.update(rew.tobytes())
        running.update(first.tobytes())
        infos = env.get_info()
        rewards[t], firsts[t] = rew, first
        complete[t] = [bool(f) and d["prev_level_complete"] == 1 for f, d in zip(first, infos)]
        level_seeds[t + 1] = [d["level_seed"] for d in infos]
        for j in range(num):
            hashes[t + 1, j] = np.frombuffer(frame_hash(obs["rgb"][j]), np.uint8)
    env.close()
    digest = running.hexdigest()
    if digest[:16] != GOLDEN_VECTOR[(game, mode)]:
        raise RuntimeError(f"vector {game} {mode}: sha256 {digest[:16]} != golden {GOLDEN_VECTOR[(game, mode)]}")
    np.savez_compressed(
        out / f"vector_{game}_{mode}.npz", meta=json.dumps({**VECTOR_SETUP, "game": game, "mode": mode}),
        actions=actions, hashes=hashes, reward=rewards, first=firsts, complete=complete,
        level_seed=level_seeds, sha256=digest,
    )  # fmt: skip
    return digest


def record_seed_streams(out: Path) -> None:
    """Level seeds over ``STREAM_RESETS`` forced resets (action -1) per setup; checks spec §1.2's vector."""
    data: dict[str, np.ndarray] = {}
    for k, (rand_seed, num, num_levels, start_level) in enumerate(SEED_STREAMS):
        env = make_env("maze", "easy", num=num, num_levels=num_levels, start_level=start_level, rand_seed=rand_seed)
        seeds = np.zeros((STREAM_RESETS + 1, num), np.int64)
        seeds[0] = [d["level_seed"] for d in env.get_info()]
        for r in range(STREAM_RESETS):
            env.act(np.full(num, -1, np.int32))
            env.observe()
            seeds[r + 1] = [d["level_seed"] for d in env.get_info()]
        env.close()
        data[f"setup_{k}"] = np.array([rand_seed, num, num_levels, start_level], np.int64)
        data[f"seeds_{k}"] = seeds
        if (rand_seed, num_levels) == (1, 0):
            for j, golden in GOLDEN_STREAM.items():
                if tuple(seeds[:2, j]) != golden:
                    raise RuntimeError(f"seed stream env {j}: {tuple(seeds[:2, j])} != golden {golden}")
    np.savez_compressed(out / "seed_streams.npz", count=len(SEED_STREAMS), **data)


def replay_frame(trace: Path, seed: int, step: int, out: Path) -> None:
    """Replay level ``seed`` of a levels trace for ``step`` steps; save Procgen's frame at that index to ``out``.

    Used by the parity tests to show a pixel diff where the trace kept only a hash.
    """
    d = np.load(trace)
    meta = json.loads(str(d["meta"]))
    rows = np.flatnonzero(d["seeds"] == seed)
    if rows.size == 0 or not 0 <= step <= meta["steps"]:
        raise SystemExit(f"seed {seed} / step {step} not in {trace.name} (steps 0..{meta['steps']})")
    env = make_env(
        meta["game"], meta["mode"], num=1, num_levels=1, start_level=seed, rand_seed=0,
        use_backgrounds=meta["use_backgrounds"], use_monochrome_assets=meta["use_monochrome_assets"],
    )  # fmt: skip
    for t in range(step):
        env.act(np.array([d["actions"][rows[0], t]], dtype=np.int32))
    _, obs, _ = env.observe()
    frame = obs["rgb"][0]
    if frame_hash(frame) != d["hashes"][rows[0], step].tobytes():
        raise SystemExit(f"replaying seed {seed} to step {step} did not reproduce the recorded frame")
    np.save(out, frame)


def record_all(out: Path, only: list[str] | None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, object] = {"procgen": "procgen-mirror 0.10.7", "levels": {}, "vector": {}, "seconds": {}}
    t_all = time.time()
    t0 = time.time()
    record_seed_streams(out)
    manifest["seconds"]["seed_streams"] = round(time.time() - t0, 1)
    for game, mode in GOLDEN_VECTOR:
        t0 = time.time()
        manifest["vector"][f"{game}_{mode}"] = record_vector(game, mode, out)
        manifest["seconds"][f"vector_{game}_{mode}"] = round(time.time() - t0, 1)
        print(f"[oracle] vector {game} {mode}: golden hash ok ({time.time() - t0:.1f}s)", flush=True)
    for cfg in LEVEL_TRACES:
        if only and cfg.name not in only:
            continue
        t0 = time.time()
        manifest["levels"][cfg.name] = record_levels(cfg, out)
        manifest["seconds"][cfg.name] = round(time.time() - t0, 1)
        size = (out / f"levels_{cfg.name}.npz").stat().st_size / 1e6
        stats = manifest["levels"][cfg.name]
        print(f"[oracle] {cfg.name}: {stats} ({time.time() - t0:.1f}s, {size:.1f} MB)", flush=True)
    manifest["seconds"]["total"] = round(time.time() - t_all, 1)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record", help="record every fixture into OUT")
    rec.add_argument("out", type=Path)
    names = [c.name for c in LEVEL_TRACES]
    rec.add_argument("--only", nargs="*", choices=names, help="record only these level traces (debugging)")
    fr = sub.add_parser("frame", help="save Procgen's frame at STEP of SEED in a levels trace as .npy")
    fr.add_argument("trace", type=Path)
    fr.add_argument("seed", type=int)
    fr.add_argument("step", type=int)
    fr.add_argument("out", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "record":
        record_all(args.out, args.only)
    else:
        replay_frame(args.trace, args.seed, args.step, args.out)


if __name__ == "__main__":
    sys.exit(main())
