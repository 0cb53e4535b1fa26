"""The collection server through its real HTTP and websocket endpoints (uvicorn on a loopback port, in-process):
episodes land in the LeRobotDataset raw, with participant, condition, level, consent version and latency; the
browser only ever gets the blindfolded view and never the level; Backspace/Enter; a closed tab resumes; a
restart keeps every finished episode once. The security points: ``test_serve_security.py``; a real browser:
``test_serve_browser.py``."""

from __future__ import annotations

import json
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
from serve_helpers import FRAME_FIELDS, LEVELS, Client, enrol, make_study, read_dataset, replay
from websockets.exceptions import ConnectionClosed

from lerobot_blindfold.procgen.gym_env import MazeEnv
from lerobot_blindfold.record.journal import DatasetBusyError
from lerobot_blindfold.serve.assignment import plan_for
from lerobot_blindfold.serve.protocol import MOVES
from lerobot_blindfold.serve.server import ServerThread


@pytest.fixture
def srv(tmp_path: Path):
    with ServerThread(make_study(), tmp_path / "study") as server:
        yield server


def test_an_episode_lands_in_the_lerobot_dataset_raw_with_its_participant_condition_and_latency(srv) -> None:
    token = enrol(srv)
    c = Client(srv, token)
    header, _ = c.start()
    ep = plan_for(srv.server.study, 0)[0]
    assert header["condition"] == ep.condition == "masked"  # participant 0 plays masked first
    moves = ["left", "up", "right", "down", "left"]
    header, _ = c.play(header, moves, lats=[None, 11.5, 12.5, 13.5, 14.5])
    assert header["done"] and header["step"] == 5
    c.send(type="ack", seq=header["seq"], lat=99.0)
    end = c.recv()
    assert end["type"] == "episode_end" and end["kept"] and end["progress"] == {"done": 1, "total": 2}
    c.close()
    out = srv.server.out
    srv.__exit__(None, None, None)  # stop: the journal goes into the dataset
    rows, per = read_dataset(out, "maze_masked")
    assert len(rows) == 1 and len(per) == 1
    row = rows[0]
    assert (row["participant"], row["condition"], row["level"], row["consent_version"]) == ("p000", "masked",
                                                                                          ep.level, "v7")
    assert row["blindfold"]["type"] == "local_view" and row["masked"] is True and row["length"] == 5
    actions = [MOVES["maze"][m] for m in moves]
    raw, _ = replay(ep.level, actions)
    assert per[0]["action"] == actions
    assert all(np.array_equal(a, b) for a, b in zip(per[0]["image"], raw, strict=True))  # raw, never masked
    assert per[0]["latency"] == [11.5, 12.5, 13.5, 14.5, 99.0]  # step t's latency came with message t + 1
    assert row["latency_ms"]["max"] == 99.0 and row["latency_ms"]["missing"] == 0
    assert json.loads((out / "data" / "maze_unmasked" / "meta" / "blindfold.json").read_text())["episodes"] == []


def test_the_browser_gets_only_the_blindfolded_view_and_never_the_level(srv) -> None:
    token = enrol(srv)
    c = Client(srv, token)
    header, image = c.start()
    ep = plan_for(srv.server.study, 0)[0]
    env = MazeEnv(render_mode="rgb_array")
    env.reset(options={"level_seed": ep.level})
    moves = ["up", "left", "down", "right", "up"]
    for i in range(len(moves) + 1):
        assert set(header) == FRAME_FIELDS
        shown = cv2.imdecode(np.frombuffer(image, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
        assert shown.shape == (512, 512, 3)
        row, col = env.agent_pixel(512)
        rr, cc = np.mgrid[:512, :512]
        far = (rr - row) ** 2 + (cc - col) ** 2 > (512 / 8 + 12) ** 2  # outside the disc, past JPEG's ringing
        assert shown[far].max() <= 16, f"step {i}: pixels outside the blindfold's disc are not black"
        near = (rr - row) ** 2 + (cc - col) ** 2 < (512 / 8 - 8) ** 2
        expected = env.render()
        assert np.abs(shown[near].astype(int) - expected[near]).mean() < 6  # inside: the game itself
        if i == len(moves) or header["done"]:
            break
        c.send(type="move", move=moves[i], seq=header["seq"])
        header, image = c.frame()
        env.step(MOVES["maze"][moves[i]])
    c.send(type="ack", seq=header["seq"])
    c.recv()
    c.send(type="next")
    header, image = c.frame()  # the unmasked block: the whole level is shown
    assert header["condition"] == "unmasked"
    shown = cv2.imdecode(np.frombuffer(image, np.uint8), cv2.IMREAD_COLOR)
    assert (shown.max(axis=2) > 40).mean() > 0.5
    everything = "\n".join(c.texts)
    assert not any(str(level)[:5] in everything for level in range(*LEVELS)), "a message named the level"
    assert "seed" not in everything and "level_seed" not in everything


def test_backspace_redoes_from_the_first_frame_and_enter_keeps_nothing(srv) -> None:
    c = Client(srv, enrol(srv))
    first, image0 = c.start()
    header, _ = c.play(first, ["up", "left"])
    c.send(type="redo", seq=header["seq"])
    header, image = c.frame()
    assert header["step"] == 0 and header["seq"] > first["seq"] and image == image0  # the same first frame
    header, _ = c.play(header, ["right", "down", "right", "down", "right"])
    c.send(type="ack", seq=header["seq"])
    assert c.recv()["kept"]
    c.send(type="next")
    header, _ = c.frame()
    header, _ = c.play(header, ["up"])
    c.send(type="skip", seq=header["seq"])
    end = c.recv()
    assert end["skipped"] and not end["kept"] and end["next"] is None  # the plan (2 episodes) is done
    c.send(type="next")
    assert "out of turn" in c.recv()["error"]
    c.close()
    out = srv.server.out
    srv.__exit__(None, None, None)
    rows, per = read_dataset(out, "maze_masked")
    assert rows[0]["redos"] == 1 and per[0]["action"] == [MOVES["maze"][m] for m in ["right", "down", "right",
                                                                                   "down", "right"]]
    assert json.loads((out / "data" / "maze_unmasked" / "meta" / "blindfold.json").read_text())["episodes"] == []
    skipped = [json.loads(line) for line in (out / "data" / "maze_unmasked" / ".journal" /
                                             "discarded.jsonl").read_text().splitlines()]
    assert len(skipped) == 1 and skipped[0]["skipped"] and skipped[0]["participant"] == "p000"


def test_a_closed_tab_resumes_at_the_same_step_and_a_second_tab_takes_over(srv) -> None:
    token = enrol(srv)
    c = Client(srv, token)
    header, _ = c.start()
    header, image = c.play(header, ["up", "left"])
    c.close()  # the tab is closed mid-episode
    time.sleep(0.2)
    c = Client(srv, token)
    hello = c.recv()
    assert hello["state"] == "playing"
    again, image_again = c.frame()
    assert (again["step"], again["seq"], image_again) == (2, header["seq"], image)
    other = Client(srv, token)  # the same link in a second tab: it plays, the first is told why it stops
    assert other.recv()["state"] == "playing"
    with pytest.raises(ConnectionClosed) as closed:
        while True:
            c.recv()
    assert closed.value.rcvd.code == 4001
    other.frame()
    header, _ = other.play(again, ["down", "right", "up"])
    assert header["done"] and header["step"] == 5
    other.close()  # closed before the acknowledgement: the episode is kept all the same
    time.sleep(0.3)
    progress = json.loads(urllib.request.urlopen(
        f"{srv.url}/organiser/progress.json?token={srv.server.participants.organiser_token}").read())
    assert progress["per_participant"][0]["datasets"]["maze_masked"]["done"] == 1
    c = Client(srv, token)
    hello = c.recv()
    assert hello["state"] == "ready" and hello["next"]["condition"] == "unmasked"


def test_a_restart_keeps_every_finished_episode_once_and_resumes_the_participant(tmp_path: Path) -> None:
    out = tmp_path / "study"
    with ServerThread(make_study(), out) as srv:
        token = enrol(srv)
        c = Client(srv, token)
        header, _ = c.start()
        header, _ = c.play(header, ["up"] * 5)
        c.send(type="ack", seq=header["seq"])
        c.recv()
        c.send(type="next")
        header, _ = c.frame()
        c.play(header, ["up"])  # in play when the server stops: not finished, replayed after the restart
        with pytest.raises(DatasetBusyError, match="another lerobot-blindfold-serve"):
            ServerThread(make_study(), out).__enter__()  # one server per study folder
    with pytest.raises(ValueError, match="the study's max_steps is 6 here but 5 in"):
        ServerThread(make_study(max_steps=6), out).__enter__()
    with ServerThread(make_study(), out) as srv:
        c = Client(srv, token)
        hello = c.recv()
        assert hello["state"] == "ready" and hello["progress"] == {"done": 1, "total": 2}
        assert hello["next"]["condition"] == "unmasked" and hello["next"]["block_done"] == 0
        c.send(type="next")
        header, _ = c.frame()
        assert header["step"] == 0
    rows = json.loads((out / "data" / "maze_masked" / "meta" / "blindfold.json").read_text())["episodes"]
    assert [r["participant"] for r in rows] == ["p000"]
