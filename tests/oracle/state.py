"""A parser for the bytes of Procgen 0.10.7's ``get_state()`` (maze and heist).

Layout (spec §6): little-endian ``i32``/``f32``; a ``str`` is an i32 length and its bytes; an RNG is
an i32 ``seeded`` flag and a ``str`` holding libstdc++'s text form of ``std::mt19937`` (624 words, then
the index). The fields come in the order Game, BasicAbstractGame (entities, then the scalars and the
grid), then the game's own fields and an end marker.

This module runs inside the oracle venv (numpy < 2) and needs nothing but NumPy.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

# Entity record: 31 little-endian 4-byte fields, in serialization order.
ENTITY_DTYPE = np.dtype(
    [
        ("x", "<f4"), ("y", "<f4"), ("vx", "<f4"), ("vy", "<f4"), ("rx", "<f4"), ("ry", "<f4"),
        ("type", "<i4"), ("image_type", "<i4"), ("image_theme", "<i4"), ("render_z", "<i4"),
        ("will_erase", "<i4"), ("collides_with_entities", "<i4"),
        ("collision_margin", "<f4"), ("rotation", "<f4"), ("vrot", "<f4"),
        ("is_reflected", "<i4"), ("fire_time", "<i4"), ("spawn_time", "<i4"), ("life_time", "<i4"),
        ("expire_time", "<i4"), ("use_abs_coords", "<i4"),
        ("friction", "<f4"),
        ("smart_step", "<i4"), ("avoids_collisions", "<i4"), ("auto_erase", "<i4"),
        ("alpha", "<f4"), ("health", "<f4"), ("theta", "<f4"), ("grow_rate", "<f4"),
        ("alpha_decay", "<f4"), ("climber_spawn_x", "<f4"),
    ]
)  # fmt: skip
assert ENTITY_DTYPE.itemsize == 124

_GAME_OPTIONS = (
    "paint_vel_info", "use_generated_assets", "use_monochrome_assets", "restrict_themes",
    "use_backgrounds", "center_agent", "debug_mode", "distribution_mode", "use_sequential_levels",
    "use_easy_jump", "plain_assets", "physics_mode", "grid_step", "level_seed_low",
    "level_seed_high", "game_type", "game_n",
)  # fmt: skip
_GAME_INTS = (
    "done", "level_complete", "action", "timeout", "current_level_seed", "prev_level_seed",
    "episodes_remaining", "episode_done", "last_reward_timer",
)  # fmt: skip
_GAME_INTS2 = ("default_action", "fixed_asset_seed", "cur_time", "is_waiting_for_step")

GAMES = ("maze", "heist")


@dataclass
class MtState:
    """A serialized ``std::mt19937``, kept as text: most callers never look inside (parsing is slow)."""

    seeded: bool
    text: bytes  # libstdc++'s form: 624 words, then the index

    def words(self) -> tuple[np.ndarray, int]:
        """The 624 state words (uint32) and the position in them."""
        parts = self.text.split()
        if len(parts) != 625:
            raise ValueError(f"mt19937 text has {len(parts)} words, expected 625")
        return np.array([int(w) for w in parts[:624]], dtype=np.uint32), int(parts[624])

    def draws_since(self, seed: int, limit: int = 100_000) -> int:
        """How many raw outputs ``mt19937(seed)`` has produced to reach this state (-1 past ``limit``)."""
        key, pos = self.words()
        bitgen = np.random.MT19937(0)
        bitgen._legacy_seeding(int(seed) & 0xFFFFFFFF)  # numpy's legacy seeding is init_genrand
        for n in range(limit + 1):
            st = bitgen.state["state"]
            if st["pos"] == pos and np.array_equal(st["key"], key):
                return n
            bitgen.random_raw()
        return -1


@dataclass
class ProcgenState:
    """The fields of one game's state that the parity fixtures need (plus the raw option ints)."""

    name: str
    options: dict[str, int]
    level_rng: MtState
    reward: float
    ints: dict[str, int]  # done, level_complete, timeout, current_level_seed, cur_time, ...
    entities: np.ndarray  # ENTITY_DTYPE (n,), in list order (agent first)
    background_index: int
    bg_pct_x: float
    step_rand_int: int
    scalars: dict[str, float]  # unit, view_dim, x_off, y_off, mixrate, maxspeed, ...
    grid: np.ndarray  # int32 (H, W), indexed [y, x]
    world_dim: int
    maze_dim: int = -1  # maze only
    num_keys: int = -1  # heist only
    has_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # heist only

    @property
    def agent(self) -> np.void:
        return self.entities[0]


class _Reader:
    """Sequential little-endian reads from a bytes object."""

    def __init__(self, buf: bytes) -> None:
        self.buf = buf
        self.off = 0

    def i32(self, n: int = 1) -> tuple[int, ...]:
        vals = struct.unpack_from(f"<{n}i", self.buf, self.off)
        self.off += 4 * n
        return vals

    def f32(self, n: int = 1) -> tuple[float, ...]:
        vals = struct.unpack_from(f"<{n}f", self.buf, self.off)
        self.off += 4 * n
        return vals

    def string(self) -> bytes:
        (n,) = self.i32()
        if n < 0 or self.off + n > len(self.buf):
            raise ValueError(f"bad string length {n} at offset {self.off - 4}")
        s = self.buf[self.off : self.off + n]
        self.off += n
        return s

    def rng(self) -> MtState:
        (seeded,) = self.i32()
        return MtState(bool(seeded), self.string())

    def array(self, dtype: np.dtype, n: int) -> np.ndarray:
        dtype = np.dtype(dtype)
        arr = np.frombuffer(self.buf, dtype=dtype, count=n, offset=self.off).copy()
        self.off += dtype.itemsize * n
        return arr


def parse_state(buf: bytes) -> ProcgenState:
    """Parse one env's ``get_state()`` bytes; raises ``ValueError`` if the layout does not fit."""
    r = _Reader(buf)
    r.i32()  # version
    name = r.string().decode()
    if name not in GAMES:
        raise ValueError(f"unsupported game {name!r}; valid: {GAMES}")
    options = dict(zip(_GAME_OPTIONS, r.i32(len(_GAME_OPTIONS))))
    r.rng()  # level_seed_rand_gen: the per-env seed stream (checked through info instead)
    level_rng = r.rng()
    (reward,) = r.f32()
    ints = dict(zip(_GAME_INTS, r.i32(len(_GAME_INTS))))
    r.f32()  # last_reward
    ints.update(zip(_GAME_INTS2, r.i32(len(_GAME_INTS2))))

    r.i32()  # grid_size
    (n_ent,) = r.i32()
    entities = r.array(ENTITY_DTYPE, n_ent)
    _, background_index = r.i32(2)
    bg_tile_ratio, bg_pct_x, char_dim = r.f32(3)
    r.i32(3)  # last_move_action, move_action, special_action
    scalars = dict(
        zip(
            ("mixrate", "maxspeed", "max_jump", "action_vx", "action_vy", "action_vrot", "center_x", "center_y"),
            r.f32(8),
        )
    )
    scalars.update(bg_tile_ratio=bg_tile_ratio, char_dim=char_dim)
    _, _, step_rand_int = r.i32(3)  # random_agent_start, has_useful_vel_info, step_rand_int
    r.rng()  # asset_rand_gen
    r.i32(3)  # main_width, main_height, out_of_bounds_object
    scalars.update(zip(("unit", "view_dim", "x_off", "y_off", "visibility", "min_visibility"), r.f32(6)))
    w, h, n = r.i32(3)
    if n != w * h:
        raise ValueError(f"grid {w}x{h} holds {n} cells")
    grid = r.array("<i4", n).reshape(h, w)  # Procgen stores cell (x, y) at y * w + x

    state = ProcgenState(
        name=name,
        options=options,
        level_rng=level_rng,
        reward=reward,
        ints=ints,
        entities=entities,
        background_index=background_index,
        bg_pct_x=bg_pct_x,
        step_rand_int=step_rand_int,
        scalars=scalars,
        grid=grid,
        world_dim=w,
    )
    if name == "maze":
        state.maze_dim, state.world_dim = r.i32(2)
    else:
        state.num_keys, state.world_dim = r.i32(2)
        (nk,) = r.i32()
        state.has_keys = r.array("<i4", nk)
    r.i32()  # end marker
    if r.off != len(buf):
        raise ValueError(f"{len(buf) - r.off} trailing bytes after the {name} state")
    return state
