"""Heist's float32 physics for a batch of envs: one compiled loop over envs, operation for operation as Procgen.

Follows ``BasicAbstractGame::game_step`` for heist (velocity mixing, 4 sub-steps with the axis order from
``step_rand_int``, wall blocking, locked-door push-outs with their recursion, pickups in reverse list order,
facing). Every float operation is spelled with explicit float32/float64 casts because the rounding of each
one is observable. The state lives in a few packed arrays (column names below) so that one kernel call
steps the whole batch with little dispatch overhead. The kernel is compiled with numba when it is
installed; without numba the very same code runs as (slow) plain Python, so results never depend on it.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is optional: it only makes the kernel fast
    from numba import njit
except ImportError:  # pragma: no cover - exercised only where numba is absent
    def njit(*args, **kwargs):  # type: ignore[no-redef]
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

from .heist_gen import EXIT, KEY, LOCKED_DOOR

F32 = np.float32
AGENT_R = F32(0.375)
AGENT_RM = F32(AGENT_R * F32(0.98))  # obj->rx * margin, the corner probe offset
POS_EPS = F32(-0.001)
HALF = F32(0.5)  # 1 - mixrate
ACCEL = F32(F32(0.5) * F32(0.75))  # mixrate * maxspeed
COMPLETION_BONUS = F32(10.0)
STEP_RAND_RANGE = 1000000  # randint(0, 1000000)

# (action_vx, action_vy) of move actions 0..8; actions >= 9 are special keys that stand still (move 4).
MOVE_X = np.array([m // 3 - 1 for m in range(9)] + [0] * 6, dtype=np.int64)
MOVE_Y = np.array([m % 3 - 1 for m in range(9)] + [0] * 6, dtype=np.int64)
# face_direction: rotation = -atan2(dy, dx) for any non-zero move, in float32.
FACING = np.array([F32(-math.atan2(float(MOVE_Y[a]), float(MOVE_X[a]))) for a in range(15)], dtype=np.float32)
NUM_ACTIONS = 15

# Column layout of the packed state arrays the kernel works on (see ``HeistCore``).
AX, AY, AVX, AVY, AROT = range(5)  # agent: float32 (N, 5)
EX, EY, ERX, ERY = range(4)  # keys/locks/gem: float32 (N, E, 4), in Procgen's list order
ETYPE, ETHEME, EALIVE = range(3)  # ... and int8 (N, E, 3)
NENT, TIME, SRAND, NDOOR, DOOR0 = range(5)  # int32 (N, 5 + MAX_DOORS): DOOR0.. = door entity ids, last first
MAX_DOORS = 3
STATUS_NEED_DRAWS = -1  # step_kernel: the pre-drawn RNG values ran out (nothing was stepped)
STATUS_BAD_ACTION = -2  # step_kernel: -2 - i means action i is out of range (nothing was stepped)


@njit(cache=True)
def _sign(v: float) -> float:
    return 1.0 if v > 0 else (0.0 if v == 0 else -1.0)


@njit(cache=True)
def _move(i, dx, dy, walls, agent) -> bool:
    """First half of ``sub_step``: move by (dx, dy), snapping to the cell edge when a corner hits a wall.

    A corner ``(nx +- 0.98 rx, ny +- 0.98 ry)`` is blocked when it is negative, past the grid
    (``out_of_bounds_object`` is WALL) or in a WALL cell; the four corners share two columns and two rows.
    """
    W = walls.shape[1]
    nx = F32(agent[i, AX] + dx)
    ny = F32(agent[i, AY] + dy)
    x0 = F32(nx - AGENT_RM)
    x1 = F32(nx + AGENT_RM)
    y0 = F32(ny - AGENT_RM)
    y1 = F32(ny + AGENT_RM)
    if x0 < 0 or y0 < 0:
        block = True
    else:
        cx0 = int(x0)  # non-negative here, so truncation is floor
        cx1 = int(x1)
        cy0 = int(y0)
        cy1 = int(y1)
        if cx1 >= W or cy1 >= W:
            block = True
        else:
            block = (walls[i, cy0, cx0] | walls[i, cy1, cx0] | walls[i, cy0, cx1] | walls[i, cy1, cx1]) != 0
    if block:
        if dx != 0:
            if dx > 0:
                nx = F32(F32(math.floor(F32(nx + AGENT_R))) - AGENT_R)
            else:
                nx = F32(F32(math.ceil(F32(nx - AGENT_R))) + AGENT_R)
        else:
            if dy > 0:
                ny = F32(F32(math.floor(F32(ny + AGENT_R))) - AGENT_R)
            else:
                ny = F32(F32(math.ceil(F32(ny - AGENT_R))) + AGENT_R)
    agent[i, AX] = nx
    agent[i, AY] = ny
    return block


@njit(cache=True)
def _sub_step(i, dx, dy, walls, agent, ent_f, ent_i, has_keys, ints, stk_h, stk_k, stk_blk) -> bool:
    """``BasicAbstractGame::sub_step`` for the agent of env ``i``; returns whether it was blocked.

    A locked door the agent overlaps pushes it out with a nested ``sub_step`` (``push_obj``), up to depth 5.
    The nesting is unrolled onto the small stacks ``stk_*`` (one frame per depth): frame ``d`` remembers
    its axis, the next door to test (doors are visited in reverse list order) and whether it was blocked.
    Only locked doors block the agent; keys, the gem and the key display never do.
    """
    n_doors = ints[i, NDOOR]
    d = 0
    stk_blk[0] = _move(i, dx, dy, walls, agent)
    stk_h[0] = dx != 0
    stk_k[0] = 0
    while True:
        entered = False
        j = stk_k[d]
        while j < n_doors:
            k = ints[i, DOOR0 + j]
            j += 1
            if not ent_i[i, k, EALIVE] or has_keys[i, ent_i[i, k, ETHEME]]:
                continue
            thx = F32(F32(AGENT_R + ent_f[i, k, ERX]) + POS_EPS)
            thy = F32(F32(AGENT_R + ent_f[i, k, ERY]) + POS_EPS)
            px = agent[i, AX]
            py = agent[i, AY]
            ex = ent_f[i, k, EX]
            ey = ent_f[i, k, EY]
            if abs(F32(px - ex)) < thx and abs(F32(py - ey)) < thy:
                stk_blk[d] = True
                stk_k[d] = j
                # push_obj(door, agent): the delta is computed in double (sign() returns a double)
                tvx = F32(0)
                tvy = F32(0)
                if stk_h[d]:
                    rsum = F32(ent_f[i, k, ERX] + AGENT_R)
                    tvx = F32(float(ex) + _sign(float(F32(px - ex))) * float(rsum) - float(px))
                else:
                    rsum = F32(ent_f[i, k, ERY] + AGENT_R)
                    tvy = F32(float(ey) + _sign(float(F32(py - ey))) * float(rsum) - float(py))
                if d < 5:
                    d += 1
                    stk_blk[d] = _move(i, tvx, tvy, walls, agent)
                    stk_h[d] = tvx != 0
                    stk_k[d] = 0
                    entered = True
                    break
                if stk_h[d]:  # no deeper push: just stop on that axis
                    agent[i, AVX] = F32(0)
                else:
                    agent[i, AVY] = F32(0)
        if entered:
            continue
        if d == 0:
            return stk_blk[0]
        d -= 1  # the nested sub_step returned (its result is ignored): stop the pushing frame's axis
        if stk_h[d]:
            agent[i, AVX] = F32(0)
        else:
            agent[i, AVY] = F32(0)


@njit(cache=True)
def step_kernel(actions, walls, agent, ent_f, ent_i, has_keys, ints, raws, reward, flags) -> int:
    """One Procgen step of every env, in place; ``ints[:, TIME]`` (cur_time) is incremented first.

    ``raws[i, t]`` is the level RNG's t-th draw after generation: step t+1 takes ``randint(0, 1000000)``
    from it. ``flags[i]`` = (gem reached, a key or door was erased so the static image is stale).
    Returns the number of envs with an erasure, or a ``STATUS_*`` code (then nothing was stepped).
    """
    n_envs = actions.shape[0]
    for i in range(n_envs):
        if actions[i] < 0 or actions[i] >= NUM_ACTIONS:
            return STATUS_BAD_ACTION - i
        if ints[i, TIME] >= raws.shape[1]:
            return STATUS_NEED_DRAWS
    stk_h = np.zeros(6, dtype=np.bool_)
    stk_k = np.zeros(6, dtype=np.int64)
    stk_blk = np.zeros(6, dtype=np.bool_)
    n_changed = 0
    for i in range(n_envs):
        t = ints[i, TIME]
        ints[i, TIME] = t + 1
        sr = np.int64(raws[i, t]) % STEP_RAND_RANGE
        ints[i, SRAND] = sr
        a = actions[i]
        ax = MOVE_X[a]
        ay = MOVE_Y[a]
        reward[i] = F32(0)
        flags[i, 0] = False
        flags[i, 1] = False

        # update_agent_velocity + decay_agent_velocity
        vx = F32(HALF * agent[i, AVX])
        vy = F32(HALF * agent[i, AVY])
        vx = F32(vx + F32(ACCEL * F32(ax)))
        vy = F32(vy + F32(ACCEL * F32(ay)))
        vx = F32(0.9 * float(vx))
        vy = F32(0.9 * float(vy))
        agent[i, AVX] = vx
        agent[i, AVY] = vy

        # basic_step_object
        speed = F32(math.sqrt(F32(F32(vx * vx) + F32(vy * vy))))
        n_sub = int(F32(F32(4) * speed))
        if n_sub < 4:
            n_sub = 4
        pct = F32(1.0 / n_sub)
        cmp = F32(abs(vx) - abs(vy))
        x_first = (sr % 2 == 0) if cmp == 0 else (cmp > 0)
        if ax != 0:
            x_first = True
        if ay != 0:
            x_first = False
        free_x = 0
        free_y = 0
        for _ in range(n_sub):
            # the velocity is re-read each time: a door push may have zeroed it
            if x_first:
                bx = _sub_step(i, F32(agent[i, AVX] * pct), F32(0), walls, agent, ent_f, ent_i, has_keys, ints,
                               stk_h, stk_k, stk_blk)
                by = _sub_step(i, F32(0), F32(agent[i, AVY] * pct), walls, agent, ent_f, ent_i, has_keys, ints,
                               stk_h, stk_k, stk_blk)
            else:
                by = _sub_step(i, F32(0), F32(agent[i, AVY] * pct), walls, agent, ent_f, ent_i, has_keys, ints,
                               stk_h, stk_k, stk_blk)
                bx = _sub_step(i, F32(agent[i, AVX] * pct), F32(0), walls, agent, ent_f, ent_i, has_keys, ints,
                               stk_h, stk_k, stk_blk)
            if not bx:
                free_x += 1
            if not by:
                free_y += 1
            if bx and by:
                break
        agent[i, AVX] = F32(agent[i, AVX] * F32(F32(free_x) / F32(n_sub)))
        agent[i, AVY] = F32(agent[i, AVY] * F32(F32(free_y) / F32(n_sub)))

        # Agent collisions, reverse list order; erasures take effect afterwards (nothing reads them before).
        px = agent[i, AX]
        py = agent[i, AY]
        for k in range(ints[i, NENT] - 1, -1, -1):
            if not ent_i[i, k, EALIVE]:
                continue
            thx = F32(ent_f[i, k, ERX] + AGENT_R)
            thy = F32(ent_f[i, k, ERY] + AGENT_R)
            if abs(F32(ent_f[i, k, EX] - px)) < thx and abs(F32(ent_f[i, k, EY] - py)) < thy:
                typ = ent_i[i, k, ETYPE]
                theme = ent_i[i, k, ETHEME]
                if typ == EXIT:
                    flags[i, 0] = True
                    reward[i] = COMPLETION_BONUS
                elif typ == KEY:
                    ent_i[i, k, EALIVE] = 0
                    has_keys[i, theme] = True
                    flags[i, 1] = True
                elif typ == LOCKED_DOOR and has_keys[i, theme]:
                    ent_i[i, k, EALIVE] = 0
                    flags[i, 1] = True
        if flags[i, 1]:
            n_changed += 1

        if ax != 0 or ay != 0:
            agent[i, AROT] = FACING[a]
    return n_changed
