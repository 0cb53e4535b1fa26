"""Control steps per second of the peg env, with and without its two wrist cameras, beside gym-hil's
PandaPickCube measured in the same run, on one CPU core.

    python benchmarks/peg_speed.py [--steps 300] [--shape square] [--core 0]

The process pins itself to one core and runs llvmpipe and BLAS single-threaded (set before MuJoCo and NumPy
load). Each env runs ``--steps`` control steps of a fixed, seeded action pattern after a warm-up; the peg
pattern descends onto the board, presses and twists (contacts included), resetting every 100 steps.

gym-hil 0.1.14 was written for MuJoCo < 3.9: its operational-space controller reads ``data.qM`` and calls
``mj_fullM(model, M, qM)``, which MuJoCo 4 replaced by ``mj_fullM(model, data, M)``. The benchmark adapts
exactly that call (``_gym_hil_mujoco4``) and changes nothing else in PandaPickCube.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

for _var in ("LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402


def _gym_hil_mujoco4() -> None:
    """Let gym-hil's opspace controller run on MuJoCo 4 (only its full-inertia call differs)."""
    import importlib

    import mujoco

    ops = importlib.import_module("gym_hil.controllers.opspace")
    env_mod = importlib.import_module("gym_hil.mujoco_gym_env")
    if getattr(env_mod, "_peg_speed_patched", False):
        return

    class _Inertia:
        def __init__(self, data: mujoco.MjData) -> None:
            self.data = data

    class _Data:
        def __init__(self, data: mujoco.MjData) -> None:
            self._data = data

        def __getattr__(self, name: str):
            return _Inertia(self._data) if name == "qM" else getattr(self._data, name)

    class _Mujoco:
        def __getattr__(self, name: str):
            fn = getattr(mujoco, name)
            if name == "mj_fullM":
                return lambda model, dst, inertia: mujoco.mj_fullM(model, inertia.data, dst)
            if not callable(fn):
                return fn
            return lambda *args, **kw: fn(*[a._data if isinstance(a, _Data) else a for a in args], **kw)

    original = env_mod.opspace
    ops.mujoco = _Mujoco()
    env_mod.opspace = lambda *args, data, **kw: original(*args, data=_Data(data), **kw)
    env_mod._peg_speed_patched = True


def _time_steps(env, actions: np.ndarray, reset_every: int, seed: int) -> float:
    env.reset(seed=seed)
    for a in actions[:10]:  # warm-up: renderer contexts, caches
        env.step(a)
    env.reset(seed=seed)
    start = time.perf_counter()
    for i, a in enumerate(actions):
        if i and i % reset_every == 0:
            env.reset(seed=seed + i)
        env.step(a)
    return len(actions) / (time.perf_counter() - start)


def peg_actions(n: int) -> np.ndarray:
    """Descend (7 steps), then press and twist back and forth: the contact-rich part of an episode."""
    t = np.arange(n) % 100
    a = np.zeros((n, 6), dtype=np.float32)
    a[:, 2] = np.where(t < 7, -1.0, -0.1)
    a[:, 5] = np.where(t < 7, 0.0, np.sign(np.sin(t / 6.0)) * 0.45)
    return a


def pick_actions(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.3, 0.3, size=(n, 7)).astype(np.float32)
    a[:, 3:6] = 0.0
    return a


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--shape", default="square")
    parser.add_argument("--core", type=int, default=None, help="CPU core to pin to (default: the last allowed)")
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        core = args.core if args.core is not None else max(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
    else:
        core = None

    import gymnasium as gym

    from lerobot_blindfold.peg.env import PegInsertionEnv

    results: list[tuple[str, str, float]] = []
    for cams, obs_type in (("2 wrist 128x128", "pixels_agent_pos"), ("none", "agent_pos")):
        env = PegInsertionEnv(shape=args.shape, obs_type=obs_type)
        results.append((f"peg ({args.shape})", cams, _time_steps(env, peg_actions(args.steps), 100, 0)))
        env.close()

    try:
        _gym_hil_mujoco4()
        import gym_hil  # noqa: F401  (registers gym_hil/*)

        for cams, image_obs in (("front + wrist 128x128", True), ("none", False)):
            env = gym.make("gym_hil/PandaPickCubeBase-v0", image_obs=image_obs, disable_env_checker=True).unwrapped
            results.append(("gym-hil PandaPickCube", cams, _time_steps(env, pick_actions(args.steps, 0), 100, 0)))
            env.close()
    except Exception as e:  # keep the peg numbers even if gym-hil cannot run here
        print(f"gym-hil PandaPickCube could not run: {type(e).__name__}: {e}", file=sys.stderr)

    ref = {cams != "none": rate for name, cams, rate in results if name.startswith("gym-hil")}
    print(f"control steps/s on one core (core {core}), {args.steps} steps each, 10 Hz control, 2 ms physics")
    print(f"{'env':26s} {'cameras':24s} {'steps/s':>9s} {'ms/step':>8s} {'vs gym-hil':>11s}")
    for name, cams, rate in results:
        base = ref.get(cams != "none")
        ratio = f"{rate / base:10.2f}x" if base else f"{'-':>11s}"
        print(f"{name:26s} {cams:24s} {rate:9.1f} {1000 / rate:8.2f} {ratio}")
    target = next(rate for name, cams, rate in results if name.startswith("peg") and cams != "none")
    print(f"target >= 150 steps/s with both cameras: {'met' if target >= 150 else 'NOT met'} ({target:.1f})")


if __name__ == "__main__":
    main()
