"""The human expert headless: injected key/gamepad events become Procgen actions, the window shows the mask."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # before pygame opens a display
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np
import pytest

from lerobot_blindfold.blindfolds.config import LocalViewConfig
from lerobot_blindfold.envs.configs import game_blindfold
from lerobot_blindfold.experts.human import HumanGameExpert
from lerobot_blindfold.procgen.gym_env import MazeEnv
from lerobot_blindfold.ui.game_input import direction_action
from lerobot_blindfold.ui.window import acquire_window, import_pygame, release_window

pg = import_pygame()


def _view(game: str = "maze", level: int = 3) -> tuple[dict, np.ndarray]:
    """The operator's blindfolded view of a real level (512 px render included) and the raw render."""
    env = MazeEnv(num_levels=1, start_level=level, render_mode="rgb_array", rand_seed=0)
    obs, _ = env.reset()
    row, col = env.agent_pixel(64)
    raw_render = env.render()
    view = {"pixels": obs["pixels"].copy(), "agent_center": np.array([row / 64, col / 64]), "render": raw_render.copy()}
    return game_blindfold(LocalViewConfig(), game).pipeline(game)(view), raw_render


def _key(key: int, up: bool = False) -> None:
    pg.event.post(pg.event.Event(pg.KEYUP if up else pg.KEYDOWN, key=key, mod=0, unicode="", scancode=0))


@pytest.fixture
def expert_factory():
    made: list[HumanGameExpert] = []

    def make(game: str = "maze", **kw) -> HumanGameExpert:
        expert = HumanGameExpert(game, max_wait_s=5.0, **kw)
        expert.open()
        pg.event.clear()
        made.append(expert)
        return expert

    yield make
    for expert in made:
        expert.close()


def test_direction_table_is_procgens() -> None:
    table = {(dx, dy): direction_action(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
    assert table == {(-1, -1): 0, (-1, 0): 1, (-1, 1): 2, (0, -1): 3, (0, 0): 4, (0, 1): 5,
                     (1, -1): 6, (1, 0): 7, (1, 1): 8}
    with pytest.raises(ValueError, match="components"):
        direction_action(2, 0)


def test_bad_game_is_refused() -> None:
    with pytest.raises(ValueError, match="choose one of"):
        HumanGameExpert("pong")


@pytest.mark.parametrize(("key", "action"), [("K_LEFT", 1), ("K_DOWN", 3), ("K_UP", 5), ("K_RIGHT", 7)])
def test_arrow_press_is_one_action_and_window_shows_the_mask(expert_factory, key: str, action: int) -> None:
    expert = expert_factory("maze")
    view, raw = _view()
    _key(getattr(pg, key))
    assert expert.act(view) == action
    shown = expert.window.shown()
    assert np.array_equal(shown, view["render"])  # exactly the masked render, 1:1
    assert not np.array_equal(shown, raw)  # ... which is not the raw render
    assert shown[0, 0].tolist() == [0, 0, 0]  # far from the agent: black


def test_presses_queue_one_step_each_and_maze_ignores_diagonals(expert_factory) -> None:
    expert = expert_factory("maze")
    view, _ = _view()
    for k in (pg.K_q, pg.K_LEFT, pg.K_c, pg.K_RIGHT, pg.K_UP):
        _key(k)
    assert [expert.act(view) for _ in range(3)] == [1, 7, 5]
    assert expert.steps == 3


def test_heist_diagonals_from_chords_and_letters(expert_factory) -> None:
    expert = expert_factory("heist")
    view, _ = _view("heist")
    _key(pg.K_UP)
    _key(pg.K_LEFT)  # together: up-left
    assert expert.act(view) == 2
    _key(pg.K_UP, up=True)
    _key(pg.K_LEFT, up=True)
    _key(pg.K_DOWN)
    _key(pg.K_RIGHT)
    assert expert.act(view) == 6
    _key(pg.K_DOWN, up=True)
    _key(pg.K_RIGHT, up=True)
    _key(pg.K_UP)  # alone: straight up once the chord window closes
    assert expert.act(view) == 5
    _key(pg.K_UP, up=True)
    for k in (pg.K_q, pg.K_e, pg.K_z, pg.K_c):
        _key(k)
    assert [expert.act(view) for _ in range(4)] == [2, 8, 0, 6]


def test_gamepad_hat_and_stick(expert_factory) -> None:
    expert = expert_factory("heist")
    view, _ = _view("heist")
    pg.event.post(pg.event.Event(pg.JOYHATMOTION, value=(1, 1), instance_id=0, joy=0, hat=0))
    assert expert.act(view) == 8
    pg.event.post(pg.event.Event(pg.JOYAXISMOTION, axis=1, value=0.9, instance_id=0, joy=0))  # stick down
    assert expert.act(view) == 3
    maze = expert_factory("maze")  # the same shared window; maze: the stronger stick axis wins
    pg.event.post(pg.event.Event(pg.JOYAXISMOTION, axis=0, value=-0.95, instance_id=1, joy=1))
    pg.event.post(pg.event.Event(pg.JOYAXISMOTION, axis=1, value=-0.6, instance_id=1, joy=1))
    pg.event.post(pg.event.Event(pg.JOYHATMOTION, value=(0, -1), instance_id=1, joy=1, hat=0))
    assert [maze.act(view) for _ in range(2)] == [1, 3]


@pytest.mark.parametrize("stop", ["escape", "quit"])
def test_escape_or_closing_the_window_stops(expert_factory, stop: str) -> None:
    expert = expert_factory("maze")
    view, _ = _view()
    if stop == "escape":
        _key(pg.K_ESCAPE)
    else:
        pg.event.post(pg.event.Event(pg.QUIT))
    assert expert.act(view) is None


def test_status_counter(expert_factory) -> None:
    expert = expert_factory("maze")
    view, _ = _view()
    expert.reset(11)
    expert.set_status("level 3")
    _key(pg.K_UP)
    expert.act(view)
    assert expert.status_line() == "episode 1  level 3  step 1"
    # the counter drawn with the frame shows the steps taken before it
    assert "episode 1  level 3  step 0" in pg.display.get_caption()[0]
    idle = HumanGameExpert("maze", max_wait_s=0.2)
    try:
        with pytest.raises(TimeoutError, match="max_wait_s"):
            idle.act(view)
    finally:
        idle.close()


def test_recorder_with_the_human_expert(tmp_path) -> None:
    """``lerobot-blindfold-record --expert.type=human``: one key press solves level 0, the data stay raw."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_blindfold.envs.procgen_configs import BlindfoldMazeEnv
    from lerobot_blindfold.experts.config import HumanExpertConfig
    from lerobot_blindfold.record.recorder import RecordConfig, RecordDatasetConfig, Recorder

    window = acquire_window(512)  # the expert will share it; open it now so events can be posted
    window.open()
    window.input_consumers += 1
    try:
        pg.event.clear()
        _key(pg.K_UP)  # level 0's cheese is right above the mouse
        cfg = RecordConfig(
            env=BlindfoldMazeEnv(train_levels="0:1"), expert=HumanExpertConfig(), blindfold=LocalViewConfig(),
            dataset=RecordDatasetConfig(repo_id="local/human", root=str(tmp_path / "ds")), progress=False,
        )
        summary = Recorder(cfg).run()
        assert np.array_equal(window.last_frame[0, 0], [0, 0, 0])  # it was shown the masked render
    finally:
        window.input_consumers -= 1
        release_window(window)
    assert summary["episodes"] == 1
    ds = LeRobotDataset("local/human", root=tmp_path / "ds")
    assert ds.num_frames == 1 and int(ds[0]["action"]) == 5
    env = MazeEnv(num_levels=1, start_level=0, rand_seed=0)
    raw = env.reset()[0]["pixels"]
    got = np.round(ds[0]["observation.image"].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
    assert np.array_equal(got, raw)
