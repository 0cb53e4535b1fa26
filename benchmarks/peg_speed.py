"""Control steps per second of the peg env, with and without its two wrist cameras, beside gym-hil's
PandaPickCube measured in the same run, on one CPU core.

    python benchmarks/peg_speed.py [--steps 300] [--shape square] [--core 0]

The process pins itself to one core and runs llvmpipe and BLAS single-threaded (set before MuJoCo and NumPy
load). Each env runs ``--steps`` control steps of a fixed, seeded action pattern after a warm-up; the peg
pattern descends onto the board, presses and twists (contacts included), resetting every 100 steps.

Like for like: our wrist cameras render without shadows or multisampling (``scene.py``: shadows cost 20x on
llvmpipe), gym-hil by default with both (8x MSAA, a shadow-casting light), so gym-hil is measured twice: as
shipped, and with our render settings (its renderer rebuilt with no MSAA, no shadow map, no shadow-casting
light); gym-hil's cameras also draw the Panda's meshes, which our wrist cameras hide (a geometry difference
the settings do not remove). The peg env is also measured with the operator's masked view (two segmentation renders per step, as the
recorder does for a blindfolded operator).

gym-hil 0.1.14 was written for MuJoCo < 3.9; ``lerobot_blindfold.lerobot_patches.gym_hil_mujoco4`` adapts the one
changed MuJoCo call of its controller and nothing else in PandaPickCube.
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


def _time_steps(env, actions: np.ndarray, reset_every: int, seed: int, per_step=None) -> float:
    """Control steps/s; ``per_step(env, obs)`` is timed with each step (the operator's view)."""
    env.reset(seed=seed)
    for a in actions[:10]:  # warm-up: renderer contexts, caches
        obs, *_ = env.step(a)
        if per_step is not None:
            per_step(env, obs)
    env.reset(seed=seed)
    start = time.perf_counter()
    for i, a in enumerate(actions):
        if i and i % reset_every == 0:
            env.reset(seed=seed + i)
        obs, *_ = env.step(a)
        if per_step is not None:
            per_step(env, obs)
    return len(actions) / (time.perf_counter() - start)


def _render_like_ours(env) -> None:
    """Rebuild gym-hil's renderer with our wrist cameras' settings: no MSAA, no shadow map, no shadow casting."""
    import mujoco

    env._viewer.close()
    env.model.vis.quality.offsamples = 0
    env.model.vis.quality.shadowsize = 0
    env.model.light_castshadow[:] = 0
    env._viewer = mujoco.Renderer(env.model, height=env._render_specs.height, width=env._render_specs.width)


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

    from lerobot_blindfold.lerobot_patches import gym_hil_mujoco4
    from lerobot_blindfold.peg.env import PegInsertionEnv
    from lerobot_blindfold.peg.mask import apply_hole_mask, operator_view

    def masked_view(env, obs) -> None:
        apply_hole_mask(operator_view(env, obs))

    results: list[tuple[str, str, str, float]] = []  # env, cameras, render settings, steps/s
    for cams, obs_type, per_step in (("2 wrist 128x128", "pixels_agent_pos", None),
                                     ("2 wrist + masked view", "pixels_agent_pos", masked_view),
                                     ("none", "agent_pos", None)):
        env = PegInsertionEnv(shape=args.shape, obs_type=obs_type)
        rate = _time_steps(env, peg_actions(args.steps), 100, 0, per_step)
        results.append((f"peg ({args.shape})", cams, "ours" if obs_type != "agent_pos" else "-", rate))
        env.close()

    try:
        gym_hil_mujoco4()
        import gym_hil  # noqa: F401  (registers gym_hil/*)

        for cams, image_obs, ours in (("front + wrist 128x128", True, False), ("front + wrist 128x128", True, True),
                                      ("none", False, False)):
            env = gym.make("gym_hil/PandaPickCubeBase-v0", image_obs=image_obs, disable_env_checker=True).unwrapped
            if ours:
                _render_like_ours(env)
            settings = "ours" if ours else ("gym-hil's (MSAA, shadows)" if image_obs else "-")
            results.append(("gym-hil PandaPickCube", cams, settings,
                            _time_steps(env, pick_actions(args.steps, 0), 100, 0)))
            env.close()
    except Exception as e:  # keep the peg numbers even if gym-hil cannot run here
        print(f"gym-hil PandaPickCube could not run: {type(e).__name__}: {e}", file=sys.stderr)

    # each row against gym-hil with the same render settings (no cameras: against gym-hil without cameras)
    ref = {settings: rate for name, _, settings, rate in results if name.startswith("gym-hil")}
    print(f"control steps/s on one core (core {core}), {args.steps} steps each, 10 Hz control, 2 ms physics")
    print(f"| env | cameras | render settings | steps/s | ms/step | vs gym-hil, same settings |")
    print("| --- | --- | --- | ---: | ---: | ---: |")
    for name, cams, settings, rate in results:
        base = ref.get(settings)
        ratio = f"{rate / base:.2f}x" if base and not name.startswith("gym-hil") else "-"
        print(f"| {name} | {cams} | {settings} | {rate:.1f} | {1000 / rate:.2f} | {ratio} |")
    target = next(rate for name, cams, _, rate in results if name.startswith("peg") and cams != "none")
    print(f"target >= 150 steps/s with both cameras: {'met' if target >= 150 else 'NOT met'} ({target:.1f})")


if __name__ == "__main__":
    main()
