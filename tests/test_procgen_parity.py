"""Bit-exact parity of the NumPy maze/heist ports with real Procgen 0.10.7 (the recorded oracle traces).

Each ``levels_*.npz`` trace is replayed through ``MazeCore``/``HeistCore`` with every recorded level in one
batch: reset to the recorded seeds, the same actions, and a level that Procgen ended (goal or timeout) is
reset to the same seed, as Procgen with ``num_levels=1`` does. Levels (grid, agent, goal, doors/keys/gem
positions), rewards, dones, agent positions and every 64x64 frame hash must match with zero mismatches.
The vector traces check ``MazeVectorEnv``/``HeistVectorEnv`` against spec §6's golden hashes (seed stream,
same-step auto-reset, info), and the seed-stream trace checks the level-seed stream over forced resets.
A test skips while the module it exercises does not exist yet; once it exists, it runs.
"""

from __future__ import annotations

import hashlib
import importlib
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

WALL, GOAL = 51, 2
PLAYER, LOCKED_DOOR, KEY, EXIT, KEY_ON_RING = 0, 1, 2, 9, 11
GOLDEN_VECTOR = {  # spec §6, first 16 hex digits of the running SHA-256
    ("maze", "easy"): "3cd857a0cbfc9c8f",
    ("maze", "hard"): "db1f95079be8ebdf",
    ("heist", "easy"): "aa4a5332046e5270",
    ("heist", "hard"): "1cebe853a475027e",
}
VARIANTS = {"maze": ("", "nobg", "mono"), "heist": ("", "long", "nobg", "mono")}
LEVEL_TRACES = [
    (game, mode, variant) for game in ("maze", "heist") for mode in ("easy", "hard") for variant in VARIANTS[game]
]
MODULES = {"maze": "lerobot_blindfold.procgen.maze", "heist": "lerobot_blindfold.procgen.heist"}
CORES = {"maze": "MazeCore", "heist": "HeistCore"}
SHOWN = 12  # mismatches spelled out in a failure message


def _trace_name(game: str, mode: str, variant: str) -> str:
    return f"{game}_{mode}" + (f"_{variant}" if variant else "")


def _hashes(frames: np.ndarray) -> np.ndarray:
    """uint8 (N, 16): blake2b-128 of each (64, 64, 3) frame's bytes, as the recorder computes them."""
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    digests = b"".join(hashlib.blake2b(f, digest_size=16).digest() for f in frames)  # hashes the buffer, no copy
    return np.frombuffer(digests, np.uint8).reshape(len(frames), 16)


class Mismatches:
    """Collects mismatches of one trace; keeps the first per (kind, level) for the failure message."""

    def __init__(self, label: str, seeds: np.ndarray, key: str = "seed") -> None:
        self.label, self.seeds, self.key = label, seeds, key  # key: what ``seeds`` holds, for the message
        self.counts: Counter[str] = Counter()
        self.levels: set[int] = set()
        self.first: dict[tuple[str, int], str] = {}

    def check(self, kind: str, step: int, bad: np.ndarray, detail=None) -> None:
        """Record levels where ``bad`` (bool (N,)) is set; ``detail(i)`` describes level i's mismatch."""
        for i in np.flatnonzero(bad).tolist():
            self.add(kind, step, i, detail)

    def add(self, kind: str, step: int, i: int, detail=None) -> None:
        """Record one mismatch of level ``i``; ``detail`` is a string or ``detail(i)`` makes one."""
        self.counts[kind] += 1
        self.levels.add(i)
        if (kind, i) not in self.first:
            text = detail(i) if callable(detail) else detail
            extra = f": {text}" if text else ""
            self.first[(kind, i)] = f"{kind} {self.key}={int(self.seeds[i])} step={step}{extra}"

    def assert_none(self) -> None:
        if not self.counts:
            return
        kinds = ", ".join(f"{k}: {v}" for k, v in self.counts.most_common())
        shown = sorted(self.first.values(), key=lambda s: int(s.split("step=")[1].split(":")[0]))[:SHOWN]
        pytest.fail(
            f"{self.label}: {sum(self.counts.values())} mismatches in {len(self.levels)} of {len(self.seeds)} "
            f"{self.key}s ({kinds}); earliest:\n  " + "\n  ".join(shown),
            pytrace=False,
        )


def _agent_state(core) -> dict[str, np.ndarray]:
    """The agent as Procgen stores it, keyed like the trace: centre, and velocity/rotation or mirror flag."""
    if core.name == "maze":
        xy = np.stack([core.x + 0.5, core.y + 0.5], 1).astype(np.float32)
        return {"agent_xy": xy, "agent_mirror": core.mirror.astype(bool)}
    return {
        "agent_xy": np.stack([core.agent_x, core.agent_y], 1),
        "agent_v": np.stack([core.agent_vx, core.agent_vy], 1),
        "agent_rot": core.agent_rot,
    }


def _check_agent(m: Mismatches, core, d, index: int) -> None:
    for key, ours in _agent_state(core).items():
        theirs = d[key][:, index]
        bad = ours != theirs
        m.check(key, index, bad if bad.ndim == 1 else bad.any(1),
                lambda i, o=ours, t=theirs: f"ours {o[i].tolist()} vs procgen {t[i].tolist()}")  # fmt: skip


def _check_maze_levels(core, d, m: Mismatches) -> None:
    n = len(d["seeds"])
    grid = d["grid"]
    levels = [core.level(i) for i in range(n)]
    m.check("grid", 0, np.array([not np.array_equal(lv.grid, grid[i]) for i, lv in enumerate(levels)]),
            lambda i: f"{int((levels[i].grid != grid[i]).sum())} cells differ")  # fmt: skip
    walls = np.array([not np.array_equal(core.walls(i), grid[i] == WALL) for i in range(n)])
    m.check("walls", 0, walls)
    goal = [tuple(int(v) for v in np.argwhere(grid[i] == GOAL)[0][::-1]) for i in range(n)]
    m.check("goal", 0, np.array([core.goal_cell(i) != goal[i] for i in range(n)]),
            lambda i: f"ours {core.goal_cell(i)} vs procgen {goal[i]}")  # fmt: skip
    for kind, ours, theirs in (
        ("maze_dim", [lv.maze_dim for lv in levels], d["maze_dim"]),
        ("background", [lv.background_index for lv in levels], d["bg"]),
        ("bg_pct_x", [lv.bg_pct_x for lv in levels], d["bg_pct_x"]),
        ("rng_draws", [lv.rng_draws for lv in levels], d["rng_draws"]),
    ):
        ours = np.asarray(ours)
        m.check(kind, 0, ours != theirs, lambda i, o=ours, t=theirs: f"ours {o[i]} vs procgen {t[i]}")


def _check_heist_levels(core, d, m: Mismatches) -> None:
    """Generated levels (``heist_gen``, which the core caches) in full; the core's copy via its queries."""
    from lerobot_blindfold.procgen.heist_gen import generate_heist_level

    seeds, grid, etype, theme = d["seeds"], d["grid"], d["ent_type"], d["ent_theme"]
    mode = json.loads(str(d["meta"]))["mode"]
    for i, seed in enumerate(seeds.tolist()):
        lv = generate_heist_level(seed, mode)
        walls = grid[i] == WALL
        gen_bad, core_bad = int((lv.walls != walls).sum()), int((core.walls(i) != walls).sum())
        if gen_bad or core_bad:
            m.add("walls", 0, i, f"{gen_bad} generated and {core_bad} core cells differ")
        for kind, ours, theirs in (
            ("num_keys", (lv.num_keys, int(core.num_keys[i])), (d["num_keys"][i],) * 2),
            ("background", lv.background_index, d["bg"][i]),
            ("bg_pct_x", lv.bg_pct_x, d["bg_pct_x"][i]),
            ("rng_draws", (lv.gen_draws, core.rng_draws(i)), (d["rng_draws"][i],) * 2),
        ):
            if np.any(np.asarray(ours) != np.asarray(theirs)):
                m.add(kind, 0, i, f"ours {ours} vs procgen {theirs}")
        # Procgen's list: agent, keys/doors/gem in scan order, key-display icons (rotated keys, screen coords).
        k = int(d["n_entities"][i])
        rec = 1 + np.flatnonzero(etype[i, 1:k] != KEY_ON_RING)
        ring = np.flatnonzero(etype[i, :k] == KEY_ON_RING)
        xy, r = d["ent_xy"][i], d["ent_r"][i]
        ours = np.stack([lv.ent_type, lv.ent_theme, lv.ent_x, lv.ent_y, lv.ent_rx, lv.ent_ry], 1)
        theirs = np.concatenate([np.stack([etype[i, rec], theme[i, rec]], 1), xy[rec], r[rec]], 1)
        if ours.shape != theirs.shape or not np.array_equal(ours.astype(np.float64), theirs):
            m.add("entities", 0, i, f"(type, theme, x, y, rx, ry) ours {ours.tolist()} vs procgen {theirs.tolist()}")
        nk = lv.num_keys
        ring_ours = np.stack([lv.ring_x, lv.ring_y, np.full(nk, lv.ring_rx), np.full(nk, lv.ring_ry)], 1)
        ring_theirs = np.concatenate([xy[ring], r[ring]], 1)
        if ring_ours.shape != ring_theirs.shape or not np.array_equal(ring_ours, ring_theirs):
            m.add("key_display", 0, i, f"ours {ring_ours.tolist()} vs procgen {ring_theirs.tolist()}")
        # The core's copy, through its queries: (theme, cell) of keys, doors and the gem.
        cell = {int(j): (int(np.floor(xy[j, 0])), int(np.floor(xy[j, 1]))) for j in rec}
        for kind, code, query in (("keys", KEY, core.keys), ("doors", LOCKED_DOOR, core.doors)):
            want = sorted((int(theme[i, j]), cell[j]) for j in cell if etype[i, j] == code)
            got = [(th, c) for th, c, alive in query(i) if alive]
            if got != want:
                m.add(kind, 0, i, f"ours {got} vs procgen {want}")
        gem_cell = next(cell[j] for j in cell if etype[i, j] == EXIT)
        if core.goal_cell(i) != gem_cell:
            m.add("goal", 0, i, f"ours {core.goal_cell(i)} vs procgen {gem_cell}")


def _heist_entity_count(core, ids) -> np.ndarray:
    """Entities left in Procgen's list for envs ``ids``: agent, keys/doors not yet erased, gem, key icons."""
    ids = np.asarray(ids, dtype=np.int64)
    alive = [sum(alive for _, _, alive in core.keys(i) + core.doors(i)) for i in ids.tolist()]
    return 2 + np.asarray(alive, dtype=np.int64) + core.num_keys[ids]


class FrameChecker:
    """Compares frame hashes; describes a mismatch by its pixel diff (a replay in Procgen if not stored)."""

    def __init__(self, d, trace: Path, oracle_frame, replays: int = 4) -> None:
        self.d, self.trace, self.oracle_frame, self.replays = d, trace, oracle_frame, replays

    def __call__(self, m: Mismatches, core, obs: np.ndarray, index: int) -> None:
        bad = (_hashes(obs) != self.d["hashes"][:, index]).any(1)
        if bad.any():
            m.check("frame", index, bad, lambda i: self.describe(core, obs, i, index))

    def describe(self, core, obs: np.ndarray, i: int, index: int) -> str:
        frames = self.d["frames"]
        agent = ", ".join(f"{k} {v[i].tolist()}" for k, v in _agent_state(core).items())
        if index < frames.shape[1]:
            ref = frames[i, index]
        elif self.replays > 0:  # each replay costs a second: only for the first few
            self.replays -= 1
            ref = self.oracle_frame(self.trace, int(self.d["seeds"][i]), index)
        else:
            return f"frame hash differs (frame not kept; {agent})"
        diff = (obs[i] != ref).any(-1)
        rows, cols = np.nonzero(diff)
        where = f" in rows {rows.min()}-{rows.max()}, cols {cols.min()}-{cols.max()}" if rows.size else ""
        return f"{int(diff.sum())} of 4096 pixels differ{where} ({agent})"


@pytest.mark.parametrize(("game", "mode", "variant"), LEVEL_TRACES, ids=lambda v: v or "main")
def test_levels_match_procgen(game: str, mode: str, variant: str, request: pytest.FixtureRequest) -> None:
    core_cls = getattr(importlib.import_module(MODULES[game]), CORES[game])
    traces: Path = request.getfixturevalue("procgen_traces")
    name = _trace_name(game, mode, variant)
    path = traces / f"levels_{name}.npz"
    d = dict(np.load(path))
    check_frames = FrameChecker(d, path, request.getfixturevalue("procgen_oracle_frame"))
    meta = json.loads(str(d["meta"]))
    seeds, actions = d["seeds"], d["actions"].astype(np.int64)
    n, steps = actions.shape
    assert len(np.unique(seeds)) == n and meta["game"] == game and meta["mode"] == mode
    m = Mismatches(f"{game} {mode} {variant or 'backgrounds'} ({name}, {n} levels x {steps} steps)", seeds)

    core = core_cls(
        n, distribution_mode=mode, use_backgrounds=meta["use_backgrounds"],
        use_monochrome_assets=meta["use_monochrome_assets"],
    )  # fmt: skip
    core.reset(np.arange(n), seeds)
    (_check_maze_levels if game == "maze" else _check_heist_levels)(core, d, m)
    _check_agent(m, core, d, 0)
    check_frames(m, core, core.observe(), 0)

    for t in range(steps):
        reward, goal = core.step(actions[:, t])
        done = goal | (core.cur_time >= core.timeout)
        rec_done = d["done"][:, t]
        m.check("reward", t + 1, reward != d["reward"][:, t],
                lambda i, r=reward, t=t: f"ours {r[i]} vs procgen {d['reward'][i, t]}")  # fmt: skip
        m.check("done", t + 1, done != rec_done, lambda i, dn=done: f"ours {bool(dn[i])} vs procgen {not dn[i]}")
        m.check("success", t + 1, goal != d["complete"][:, t])
        if rec_done.any():  # Procgen's schedule, so one mismatch does not desynchronize the rest
            ids = np.flatnonzero(rec_done)
            core.reset(ids, seeds[ids])
        # Procgen's state after a step, like its frame, already shows the next episode on a done step.
        if game == "heist":  # around each change of Procgen's count, and everywhere every 16 steps (slow queries)
            counts = d["step_entities"]
            rec_count = counts[:, t]
            changes = (rec_count != counts[:, t - 1]) | (rec_count != counts[:, min(t + 1, steps - 1)])
            ids = np.arange(n) if t % 16 == 0 else np.flatnonzero(changes)
            count = _heist_entity_count(core, ids)
            m.check("entity_count", t + 1, np.isin(np.arange(n), ids[count != rec_count[ids]]),
                    lambda i, t=t: f"ours {_heist_entity_count(core, [i])[0]} vs procgen {rec_count[i]}")  # fmt: skip
        _check_agent(m, core, d, t + 1)
        check_frames(m, core, core.observe(), t + 1)
    m.assert_none()


def test_fixtures_cover_every_trace(request: pytest.FixtureRequest) -> None:
    """The recorder and this file agree on the trace list (a renamed trace must not go unreplayed)."""
    traces: Path = request.getfixturevalue("procgen_traces")
    manifest = json.loads((traces / "manifest.json").read_text())
    assert set(manifest["levels"]) == {_trace_name(*t) for t in LEVEL_TRACES}
    golden = {f"{game}_{mode}": digest for (game, mode), digest in GOLDEN_VECTOR.items()}
    assert {k: v[:16] for k, v in manifest["vector"].items()} == golden


@pytest.mark.parametrize(("game", "mode"), list(GOLDEN_VECTOR))
def test_vector_env_golden_hash(game: str, mode: str, request: pytest.FixtureRequest) -> None:
    importlib.import_module(MODULES[game])
    gym_env = importlib.import_module("lerobot_blindfold.procgen.gym_env")
    traces: Path = request.getfixturevalue("procgen_traces")
    d = dict(np.load(traces / f"vector_{game}_{mode}.npz"))
    setup = json.loads(str(d["meta"]))
    cls = gym_env.MazeVectorEnv if game == "maze" else gym_env.HeistVectorEnv
    env = cls(
        setup["num"], num_levels=setup["num_levels"], start_level=setup["start_level"],
        distribution_mode=mode, rand_seed=setup["rand_seed"],
    )  # fmt: skip
    m = Mismatches(f"{cls.__name__} {mode} (golden vector run)", np.arange(setup["num"]), key="env")
    obs, info = env.reset()
    m.check("level_seed", 0, np.asarray(info["level_seed"]) != d["level_seed"][0])
    m.check("frame", 0, (_hashes(obs["pixels"]) != d["hashes"][0]).any(1))
    running = hashlib.sha256()
    for t in range(setup["steps"]):
        obs, rew, terminated, truncated, info = env.step(d["actions"][t])
        pixels = np.asarray(obs["pixels"])
        rew32, first = np.asarray(rew, np.float32), np.asarray(terminated) | np.asarray(truncated)
        assert pixels.dtype == np.uint8 and pixels.shape == (setup["num"], 64, 64, 3)
        running.update(pixels.tobytes())
        running.update(rew32.tobytes())
        running.update(first.tobytes())
        m.check("reward", t + 1, rew32 != d["reward"][t])
        m.check("first", t + 1, first != d["first"][t])
        m.check("terminated", t + 1, np.asarray(terminated) != (d["first"][t] & d["complete"][t]))
        m.check("prev_level_complete", t + 1, (np.asarray(info["prev_level_complete"]) == 1) != d["complete"][t])
        m.check("level_seed", t + 1, np.asarray(info["level_seed"]) != d["level_seed"][t + 1],
                lambda i, s=info["level_seed"], t=t: f"ours {s[i]} vs procgen {d['level_seed'][t + 1, i]}")  # fmt: skip
        m.check("frame", t + 1, (_hashes(pixels) != d["hashes"][t + 1]).any(1))
    m.assert_none()
    assert running.hexdigest() == str(d["sha256"])
    assert running.hexdigest()[:16] == GOLDEN_VECTOR[(game, mode)]


def test_level_seed_streams(request: pytest.FixtureRequest) -> None:
    """Every ``reset()`` of the vector env draws the next seed of each env's stream, as Procgen's resets do."""
    importlib.import_module(MODULES["maze"])
    gym_env = importlib.import_module("lerobot_blindfold.procgen.gym_env")
    traces: Path = request.getfixturevalue("procgen_traces")
    d = np.load(traces / "seed_streams.npz")
    for k in range(int(d["count"])):
        rand_seed, num, num_levels, start_level = (int(v) for v in d[f"setup_{k}"])
        expected = d[f"seeds_{k}"]
        env = gym_env.MazeVectorEnv(num, num_levels=num_levels, start_level=start_level, rand_seed=rand_seed)
        got = np.stack([np.asarray(env.reset()[1]["level_seed"]) for _ in range(len(expected))])
        assert np.array_equal(got, expected), (
            f"rand_seed={rand_seed} num_levels={num_levels} start_level={start_level}: first differing reset "
            f"{int(np.argmax((got != expected).any(1)))}\nours {got.tolist()}\nprocgen {expected.tolist()}"
        )
