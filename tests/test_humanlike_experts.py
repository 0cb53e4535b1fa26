"""The human-like scripted experts (``--expert.player=humanlike``): calibrated to the paper's people, varied,
reproducible; and the optimal experts unchanged by their arrival."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_blindfold.blindfolds.config import LocalViewConfig, NoBlindfoldConfig
from lerobot_blindfold.envs.procgen_configs import BlindfoldHeistEnv, BlindfoldMazeEnv
from lerobot_blindfold.experts.boltzmann import boltzmann_choice, distance_field
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, ExpertConfig, InformedExpertConfig
from lerobot_blindfold.record.calibration import OPTIMAL_MAZE_STEPS, play, recording, target_steps
from lerobot_blindfold.record.config import as_applied
from lerobot_blindfold.record.recorder import Recorder

GOLDEN = Path(__file__).parent / "data" / "optimal_experts.json"
ENVS = {"maze": BlindfoldMazeEnv, "heist": BlindfoldHeistEnv}
KINDS = {"informed": InformedExpertConfig, "blindfolded": BlindfoldedExpertConfig}


def env(game: str, levels: str = "0:100"):
    return ENVS[game](train_levels=levels, unseen_levels="1000:max")


def fingerprint(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in sorted(arrays):
        h.update(key.encode())
        h.update(arrays[key].tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("key", json.loads(GOLDEN.read_text()))
def test_optimal_experts_unchanged(key: str) -> None:
    """Every array of the optimal experts' demonstrations (frames, actions, rewards) equals what the experts
    recorded before the human-like players existed (tests/data/optimal_experts.json, written at ec7a51d)."""
    golden = json.loads(GOLDEN.read_text())[key]
    env_type, kind = key.split("/")
    game = {"blindfold_maze": "maze", "blindfold_heist": "heist"}[env_type]
    blindfold = NoBlindfoldConfig() if kind == "informed" else LocalViewConfig()
    cfg = recording(env(game, golden["train_levels"]), KINDS[kind](), blindfold, golden["episodes_per_level"],
                    golden["seed"])
    got = {spec.name: {"length": info["length"], "success": info["success"], "sha256": fingerprint(arrays)}
           for spec, arrays, info in Recorder(cfg).demonstrations()}
    assert got == golden["episodes"]


def test_optimal_maze_steps_are_the_calibrations_reference() -> None:
    """The heist targets scale by the maze people's steps over these optimal maze steps: they must still hold."""
    for kind, steps in OPTIMAL_MAZE_STEPS.items():
        assert play(recording(env("maze"), KINDS[kind]())).mean_steps == pytest.approx(steps, abs=0.05)


@pytest.mark.parametrize("game,kind", [("maze", "informed"), ("maze", "blindfolded"),
                                       ("heist", "informed"), ("heist", "blindfolded")])
def test_calibrated_to_the_papers_people_and_varied(game: str, kind: str) -> None:
    """On the 100 training levels, 4 demonstrations each, seed 0: mean steps within 10% of the target (maze: the
    paper's people; heist: the optimal expert's steps x the people's overhead), every demonstration a success,
    and at least 95 levels with more than one distinct trajectory (the optimal informed one has 1 on every level)."""
    e = env(game)
    human = play(recording(e, KINDS[kind](player="humanlike")))
    optimal = play(recording(e, KINDS[kind]())) if game == "heist" else None
    target = target_steps(e.facts, kind, None if optimal is None else optimal.mean_steps)
    assert abs(human.mean_steps - target) <= 0.1 * target, (human.mean_steps, target)
    assert human.success_rate == 1.0
    assert human.varied_levels >= 95, human.varied_levels


def test_same_seed_same_demonstration() -> None:
    for game in ENVS:
        for kind, cls in KINDS.items():
            cfg = recording(env(game, "0:6"), cls(player="humanlike"), episodes_per_level=2)
            first = [fingerprint(a) for _, a, _ in Recorder(cfg).demonstrations()]
            again = [fingerprint(a) for _, a, _ in Recorder(cfg).demonstrations()]
            other = [fingerprint(a) for _, a, _ in Recorder(recording(env(game, "0:6"), cls(player="humanlike"),
                                                                      episodes_per_level=2, seed=1)).demonstrations()]
            assert first == again, (game, kind)
            assert first != other, (game, kind)  # the base seed reaches the player's draws


def test_beta_moves_the_player_between_random_and_optimal() -> None:
    """More rational, fewer steps: beta 0.5 wanders, beta 8 nearly takes the shortest path."""
    e = env("maze", "0:30")
    steps = {beta: play(recording(e, InformedExpertConfig(player="humanlike", beta=beta))).mean_steps
             for beta in (0.5, 8.0)}
    optimal = play(recording(e, InformedExpertConfig())).mean_steps
    assert steps[0.5] > 2 * optimal
    assert optimal <= steps[8.0] < 1.1 * optimal


def test_boltzmann_choice_frequencies() -> None:
    rng = np.random.default_rng(0)
    draws = np.bincount([boltzmann_choice(rng, np.array([1.0, 2.0, np.inf]), 1.0) for _ in range(20000)],
                        minlength=3)
    assert draws[2] == 0  # an infinite cost is never drawn
    assert draws[0] / draws[1] == pytest.approx(np.e, rel=0.05)
    grid = np.array([[True, True, True], [False, False, True], [True, True, True]])  # [y, x]: a corridor bend
    dist = distance_field(grid, [(0, 0)])
    assert dist[2, 0] == 6 and dist[0, 2] == 2 and np.isinf(dist[1, 0])


@pytest.mark.parametrize("kwargs,message", [
    ({"player": "people"}, "--expert.player='people' is not valid; choose one of ['optimal', 'humanlike']"),
    ({"beta": 1.0}, "--expert.beta=1.0 sets the human-like player's rationality; add --expert.player=humanlike"),
    ({"player": "humanlike", "beta": -1.0}, "--expert.beta=-1.0 is not a rationality"),
    ({"player": "humanlike", "beta": float("nan")}, "--expert.beta=nan is not a rationality"),
])
def test_bad_player_settings_are_one_line(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        InformedExpertConfig(**kwargs)


def test_a_game_without_a_humanlike_player_is_refused() -> None:
    with pytest.raises(ValueError, match="the informed expert of 'peg' has no human-like player"):
        InformedExpertConfig(player="humanlike").build("peg")


def test_datasets_recorded_before_players_resume_as_optimal() -> None:
    """meta/blindfold.json of a dataset recorded before the players existed names only the expert's type."""
    new = {"expert": {"type": "informed", "player": "optimal", "beta": None}, "blindfold": {"type": "none"}}
    old = {"expert": {"type": "informed"}, "blindfold": {"type": "none"}}
    assert as_applied(new, "maze") == as_applied(old, "maze")
    human = {"expert": {"type": "informed", "player": "humanlike", "beta": None}, "blindfold": {"type": "none"}}
    assert as_applied(human, "maze") != as_applied(old, "maze")


def test_experiment_arms_take_the_player() -> None:
    from lerobot_blindfold.experiments.arms import ArmConfig
    from lerobot_blindfold.experiments.config import ExperimentConfig, upgrade_config

    cfg = ExperimentConfig(expert_player="humanlike",
                           arms=["informed", ArmConfig("bf-optimal", "blindfolded", player="optimal")])
    informed, blind = cfg.arm_specs
    assert cfg.expert_for(informed) == InformedExpertConfig(player="humanlike")
    assert cfg.expert_for(blind) == BlindfoldedExpertConfig(player="optimal")
    assert isinstance(cfg.expert_for(ArmConfig("r", "random")), ExpertConfig)
    with pytest.raises(ValueError, match="--expert_player='human' is not valid"):
        ExperimentConfig(expert_player="human")
    # A folder written before the players: its config.json has none, and it was recorded by optimal experts.
    assert upgrade_config({"preset": "maze-quick"})["expert_player"] == "optimal"
    # ... and its arms written as dicts have no player: theirs is the experiment's, as today's None says.
    from lerobot_blindfold.experiments.config import encode_config

    old_arm = {"name": "wide", "expert": "blindfolded", "extended": False, "blindfold": {"type": "local_view"}}
    assert upgrade_config({"arms": ["informed", old_arm]})["arms"] == ["informed", {**old_arm, "player": None}]
    today = encode_config(ExperimentConfig(arms=["informed", ArmConfig("wide", "blindfolded", LocalViewConfig(radius=0.3))]))
    before = {k: v for k, v in today.items() if k != "expert_player"}
    before["arms"] = [a if isinstance(a, str) else {k: v for k, v in a.items() if k != "player"} for a in today["arms"]]
    assert before != today and upgrade_config(before) == today
