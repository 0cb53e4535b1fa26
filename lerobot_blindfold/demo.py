"""``lerobot-blindfold-demo``: the maze played by a random, an informed and a blindfolded expert.

Prints each expert's success rate and mean steps on a few levels and writes ``demo.png``: one level as a
human sees it, the same view through the blindfold, and the paths both scripted experts took.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from lerobot_blindfold.blindfolds.config import NoBlindfoldConfig
from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig, RandomExpertConfig
from lerobot_blindfold.pictures import sheet
from lerobot_blindfold.record.procgen_source import ProcgenSource


def play(source: ProcgenSource, env, expert, blindfold, level: int, seed: int) -> tuple[bool, list]:
    """One episode; returns (success, the agent's 512-px positions)."""
    obs = env.reset(options={"level_seed": level})[0]
    expert.reset(seed)
    trail = [env.agent_pixel(512)]
    while True:
        view = blindfold(source.view(env, obs, False))
        obs, _, terminated, truncated, _ = env.step(expert.act(view, env if expert.privileged else None))
        trail.append(env.agent_pixel(512))
        if terminated or truncated:
            return terminated, trail


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--levels", type=int, default=20, help="levels to play (seeds 0..N-1)")
    ap.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    args = ap.parse_args()
    cfg = BlindfoldMazeEnv()
    source = ProcgenSource(cfg)
    env = source.make_env()
    experts = {
        "random": (RandomExpertConfig(), NoBlindfoldConfig()),
        "informed": (InformedExpertConfig(), NoBlindfoldConfig()),
        "blindfolded": (BlindfoldedExpertConfig(), cfg.facts.blindfold),
    }
    trails: dict[str, list] = {}
    shown = 0
    print(f"{'expert':<12} {'success':>8} {'mean steps':>11}")
    for name, (ecfg, bcfg) in experts.items():
        expert, blindfold = ecfg.build(cfg.facts.name, cfg.gym_kwargs), bcfg.pipeline(cfg.facts.name)
        results = [play(source, env, expert, blindfold, level, level) for level in range(args.levels)]
        if name == "informed":  # picture the level with the longest shortest path
            shown = int(np.argmax([len(t) for _, t in results]))
        trails[name] = results[shown][1]
        steps = [len(t) - 1 for _, t in results]
        print(f"{name:<12} {np.mean([s for s, _ in results]):>8.0%} {np.mean(steps):>11.1f}")
    env.reset(options={"level_seed": shown})
    full = env.render()
    masked = cfg.facts.blindfold.pipeline(cfg.facts.name)(
        {"render": full.copy(), "agent_center": np.array(env.agent_pixel(512)) / 512}
    )["render"]
    panels = [Image.fromarray(full), Image.fromarray(masked), Image.fromarray(full)]
    draw = ImageDraw.Draw(panels[2])
    for name, colour in (("informed", (0, 200, 255)), ("blindfolded", (255, 60, 60))):
        draw.line([(c, r) for r, c in trails[name]], fill=colour, width=6 if name == "blindfolded" else 10)
    picture = sheet([panels], [f"level {shown} as a sighted person sees it", "the blindfolded operator's view",
                               "paths: informed (blue), blindfolded (red)"],
                    title=f"maze level {shown}: the informed expert took {len(trails['informed']) - 1} steps, the "
                          f"blindfolded one {len(trails['blindfolded']) - 1}")
    args.out.mkdir(parents=True, exist_ok=True)
    picture.save(args.out / "demo.png")
    print(f"wrote {args.out / 'demo.png'} (level {shown}: full view | blindfolded view | informed (blue) and "
          f"blindfolded (red) paths)")


if __name__ == "__main__":
    main()
