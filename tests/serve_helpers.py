"""What the collection server's tests share: a tiny two-condition maze study on distinctive levels, a participant's
websocket client as the page's script speaks it, enrolment, HTTP status probes, and the raw frames an episode
must have (a fresh env replaying its actions) next to what the served LeRobotDataset holds."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

from lerobot_blindfold.procgen.gym_env import MazeEnv
from lerobot_blindfold.serve.protocol import unpack_frame
from lerobot_blindfold.serve.server import ServerThread
from lerobot_blindfold.serve.study import StudyConfig

LEVELS = (123457, 123460)  # distinctive numbers: a message that named a level would show one of them
STUDY = {
    "name": "t", "participants": 3, "max_steps": 5, "consent_version": "v7", "flush_every": 100,
    "games": [{"game": "maze", "levels": f"{LEVELS[0]}:{LEVELS[1]}", "repeats": 1}],
    "conditions": [{"name": "masked", "blindfold": {"type": "local_view"}},
                   {"name": "unmasked", "blindfold": {"type": "none"}}],
}
FRAME_FIELDS = {"type", "seq", "step", "limit", "done", "success", "mime", "progress", "game", "condition", "masked",
                "instructions", "episode", "block_done", "block_total"}


def make_study(**over) -> StudyConfig:
    return StudyConfig.from_dict({**STUDY, **over})


class Client:
    """A participant's websocket, as the page's script speaks it; every text message is kept for inspection."""

    def __init__(self, srv: ServerThread, token: str, **kw) -> None:
        self.ws = connect(f"ws://127.0.0.1:{srv.port}/ws/{token}", open_timeout=10, **kw).__enter__()
        self.texts: list[str] = []

    def send(self, **msg) -> None:
        self.ws.send(json.dumps(msg))

    def recv(self, timeout: float = 10):
        data = self.ws.recv(timeout)
        if isinstance(data, str):
            self.texts.append(data)
            return json.loads(data)
        header, image = unpack_frame(data)
        self.texts.append(json.dumps(header))
        return header, image

    def frame(self):
        out = self.recv()
        assert isinstance(out, tuple), out
        return out

    def start(self):
        """Consent if asked, then the next level's first frame."""
        hello = self.recv()
        assert hello["type"] == "hello", hello
        if hello["state"] == "consent":
            self.send(type="consent", version="v7")
            hello = self.recv()
        self.send(type="next")
        return self.frame()

    def play(self, header, moves: list[str], lats=None):
        for i, move in enumerate(moves):
            self.send(type="move", move=move, seq=header["seq"], lat=None if lats is None else lats[i])
            header, image = self.frame()
            if header["done"]:
                break
        return header, image

    def close(self) -> None:
        self.ws.close()


def enrol(srv: ServerThread) -> str:
    req = urllib.request.Request(f"{srv.url}/join/{srv.server.participants.join_token}", method="POST", data=b"")
    with urllib.request.urlopen(req) as resp:
        return resp.geturl().rsplit("/", 1)[1]


def status(url: str, method: str = "GET", headers: dict | None = None, data: bytes | None = None) -> int:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, method=method, headers=headers or {}, data=data)) as r:
            return r.status
    except urllib.error.HTTPError as err:
        return err.code


def replay(level: int, actions: list[int]) -> tuple[list[np.ndarray], MazeEnv]:
    """The raw 64 px observations of an episode (the frame each action was taken on), from a fresh env."""
    env = MazeEnv()
    obs, _ = env.reset(options={"level_seed": level})
    frames = []
    for a in actions:
        frames.append(obs["pixels"])
        obs, *_ = env.step(a)
    return frames, env


def read_dataset(out: Path, key: str) -> tuple[list[dict], dict[int, dict]]:
    """(episode rows of meta/blindfold.json, frames per episode) of a served dataset, through LeRobotDataset."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = out / "data" / key
    rows = json.loads((root / "meta" / "blindfold.json").read_text())["episodes"]
    ds = LeRobotDataset(f"local/t_{key}", root=root)
    per: dict[int, dict] = {}
    for i in range(len(ds)):
        item = ds[i]
        ep = per.setdefault(int(item["episode_index"]), {"image": [], "action": [], "latency": []})
        ep["image"].append((item["observation.image"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
        ep["action"].append(int(item["action"]))
        ep["latency"].append(float(item["client_latency_ms"]))
    return rows, per
