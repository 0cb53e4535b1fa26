"""Simulated participants: scripted experts that play a study through the participant's protocol.

A bot joins through the recruitment link, consents, and plays its plan over a websocket exactly as a browser
would (one ``move`` per frame, ``ack`` on the last frame, ``next`` between levels). To choose its moves it keeps
a mirror of the game: the study config and its participant number (from the organiser's progress) give it the
plan, so it resets its own env to the level the server plays, and the scripted expert of the condition acts on
the mirror (the blindfolded expert on the mirror's blindfolded view when the condition masks, the informed one
otherwise). The server's frames never tell the bot the level; a mirror that drifts (a ``done`` the server does
not report) is counted as a desync and the level redone. Used by ``benchmarks/serve_load.py`` and the tests.
"""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys
import time
import urllib.request
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig
from lerobot_blindfold.record.sources import make_source

from .assignment import PlannedEpisode, plan_for
from .datasets import env_config
from .protocol import MOVES, unpack_frame
from .study import StudyConfig


def join(base_url: str, join_token: str) -> str:
    """Enrol through the recruitment link (POST, as the join page's button); the participant token."""
    req = urllib.request.Request(f"{base_url}/join/{join_token}", method="POST", data=b"")
    with urllib.request.urlopen(req, timeout=120) as resp:  # follows the 303 to /p/<token>
        return resp.geturl().rstrip("/").rsplit("/", 1)[1]


def organiser_progress(base_url: str, organiser_token: str) -> dict[str, Any]:
    req = urllib.request.Request(f"{base_url}/organiser/progress.json",
                                 headers={"Authorization": f"Bearer {organiser_token}"})
    with urllib.request.urlopen(req, timeout=120) as resp:
        return json.loads(resp.read())


@dataclass
class BotStats:
    rtt_ms: list[float] = field(default_factory=list)  # move sent -> its frame received
    steps: int = 0
    ended: list[tuple[str, str, bool]] = field(default_factory=list)  # (dataset, name, kept) the server confirmed
    reconnects: int = 0
    desyncs: int = 0
    errors: list[str] = field(default_factory=list)
    finished: bool = False


class _Mirror:
    """The bot's own copy of one (game, condition): env, blindfold and the scripted expert."""

    def __init__(self, study: StudyConfig, game: str, condition: str) -> None:
        env_cfg = env_config(study, game)
        self.source = make_source(env_cfg)
        self.env = self.source.make_env()
        self.blindfold = study.condition(condition).blindfold_config().pipeline(game)
        kind = BlindfoldedExpertConfig if study.condition(condition).masked else InformedExpertConfig
        self.expert = kind().build(game, env_cfg.gym_kwargs)
        self.to_move = {a: m for m, a in MOVES[game].items()}
        self.moves = sorted(MOVES[game])

    def start(self, ep: PlannedEpisode, limit: int) -> None:
        self.obs = self.source.reset(self.env, ep.spec)
        self.expert.reset(ep.seed)
        self.blindfold.reset()
        for step in self.blindfold.steps:
            if hasattr(step, "seed"):
                step.seed = ep.seed
                step.reset()
        self.steps, self.done, self.limit = 0, False, limit

    def choose(self, rng: np.random.Generator) -> tuple[str, int]:
        view = self.blindfold(self.source.view(self.env, self.obs, with_render=False))
        action = self.expert.act(view, self.env if self.expert.privileged else None)
        move = self.to_move.get(int(action)) if action is not None else None
        if move is None:  # an expert's no-op: any move will do
            move = self.moves[int(rng.integers(len(self.moves)))]
        return move, MOVES[self.source.game][move]

    def step(self, action: int) -> None:
        self.obs, _, terminated, truncated, _ = self.env.step(self.source.to_env_action(action))
        self.steps += 1
        self.done = bool(terminated or truncated or self.steps >= self.limit)


class SimulatedParticipant:
    """One bot. ``think_s``: mean pause between a frame and the next key (a person's pace); ``drop_after_steps``
    closes the connection (a closed tab) after that many moves, once, then comes back."""

    def __init__(self, base_url: str, study: StudyConfig, token: str, organiser_token: str, think_s: float = 0.15,
                 seed: int = 0, max_episodes: int | None = None, drop_after_steps: int | None = None) -> None:
        self.ws_url = base_url.replace("http://", "ws://", 1) + f"/ws/{token}"
        self.base_url, self.study, self.organiser_token = base_url, study, organiser_token
        self.think_s, self.max_episodes, self.drop_after_steps = think_s, max_episodes, drop_after_steps
        self.rng = np.random.default_rng(seed)
        self.stats = BotStats()
        self.plan: list[PlannedEpisode] | None = None
        self.pid: str | None = None
        self.mirrors: dict[str, _Mirror] = {}
        self.mirror: _Mirror | None = None
        self.pending: tuple[float, int, int] | None = None  # (sent at, action, connection) of the move in flight
        self.last_rtt: float | None = None
        self.connection = 0

    async def run(self, until: float) -> BotStats:
        """Play until the plan is done, ``max_episodes`` ended, or the monotonic clock passes ``until``;
        reconnect whenever the connection drops (a closed tab, a restarted server)."""
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed, InvalidHandshake

        while time.monotonic() < until and not self._stop():
            self.connection += 1
            try:
                async with connect(self.ws_url, max_size=2**22, open_timeout=10) as ws:
                    if await self._play(ws, until) == "dropped":
                        self.stats.reconnects += 1
            except (ConnectionClosed, InvalidHandshake, OSError, TimeoutError):
                self.stats.reconnects += 1
                await asyncio.sleep(0.2)
        return self.stats

    def _stop(self) -> bool:
        return self.stats.finished or (self.max_episodes is not None and len(self.stats.ended) >= self.max_episodes)

    async def _send(self, ws: Any, obj: dict[str, Any]) -> None:
        await ws.send(json.dumps(obj))

    async def _play(self, ws: Any, until: float) -> str:
        async for data in ws:
            if isinstance(data, str):
                m = json.loads(data)
                if m["type"] == "hello":
                    await self._hello(ws, m)
                    if m["state"] == "finished":
                        self.stats.finished = True
                        return "finished"
                elif m["type"] == "episode_end":
                    ep = self.plan[m["episode"]]
                    self.stats.ended.append((ep.dataset, ep.name, bool(m["kept"])))
                    self.mirror = None
                    if m["next"] is None:
                        self.stats.finished = True
                        return "finished"
                    if self._stop() or time.monotonic() >= until:
                        return "stopped"
                    await self._send(ws, {"type": "next"})
                elif m["type"] == "error":
                    self.stats.errors.append(m["error"])
                    return "error"
                continue
            header, _ = unpack_frame(data)
            self.last_rtt = None
            if self.pending is not None and self.pending[2] == self.connection:  # not across a reconnect
                self.last_rtt = (time.perf_counter() - self.pending[0]) * 1000
                self.stats.rtt_ms.append(self.last_rtt)
            if not self._follow(header):
                self.stats.desyncs += 1
                self.pending = None
                await self._send(ws, {"type": "redo", "seq": header["seq"]})
                continue
            self.pending = None
            if header["done"]:
                await self._send(ws, {"type": "ack", "seq": header["seq"], "lat": self.last_rtt})
                continue
            if time.monotonic() >= until:
                return "stopped"  # mid-episode, as a person closing the tab
            if self.drop_after_steps is not None and self.stats.steps >= self.drop_after_steps:
                self.drop_after_steps = None
                return "dropped"
            move, action = self.mirror.choose(self.rng)
            await asyncio.sleep(float(self.rng.uniform(0.5, 1.5)) * self.think_s)
            self.pending = (time.perf_counter(), action, self.connection)
            self.stats.steps += 1
            await self._send(ws, {"type": "move", "move": move, "seq": header["seq"], "lat": self.last_rtt})
        return "closed"

    async def _hello(self, ws: Any, m: dict[str, Any]) -> None:
        if self.plan is None:
            self.pid = m["pid"]
            progress = await asyncio.to_thread(organiser_progress, self.base_url, self.organiser_token)
            index = next(p["index"] for p in progress["per_participant"] if p["pid"] == self.pid)
            self.plan = plan_for(self.study, index)
        if m["state"] == "consent":
            await self._send(ws, {"type": "consent", "version": m["consent_version"]})
        elif m["state"] == "ready":
            self.mirror, self.pending = None, None  # a restarted server replays an unfinished level from frame 0
            await self._send(ws, {"type": "next"})

    def _follow(self, header: dict[str, Any]) -> bool:
        """Bring the mirror to the server's frame; False when it cannot be (a desync)."""
        ep = self.plan[header["episode"]]
        if header["step"] == 0:
            if ep.dataset not in self.mirrors:
                self.mirrors[ep.dataset] = _Mirror(self.study, ep.game, ep.condition)
            self.mirror = self.mirrors[ep.dataset]
            self.mirror.start(ep, header["limit"])
            return True
        if self.mirror is None:
            return False
        if self.pending is not None and header["step"] == self.mirror.steps + 1:
            self.mirror.step(self.pending[1])
        if header["step"] != self.mirror.steps:
            return False
        return self.mirror.done == header["done"]


def make_bots(base_url: str, study: StudyConfig, join_token: str, organiser_token: str, n: int,
              think_s: float = 0.15, **kw: Any) -> list[SimulatedParticipant]:
    """``n`` bots, enrolled one after another (so participant k is the k-th bot)."""
    tokens = [join(base_url, join_token) for _ in range(n)]
    return [SimulatedParticipant(base_url, study, t, organiser_token, think_s, seed=i, **kw)
            for i, t in enumerate(tokens)]


async def play(bots: list[SimulatedParticipant], duration_s: float) -> list[BotStats]:
    until = time.monotonic() + duration_s
    return list(await asyncio.gather(*(b.run(until) for b in bots)))


# -- a server in a child process (the load benchmark, the kill test) ---------------------------------
class ServerProcess:
    """``lerobot-blindfold-serve`` as a child process on a free loopback port; ``kill()`` is SIGKILL. A restart
    (``start()`` again) listens on the same port, so the bots' links stay valid, as a restarted study's would.
    ``with ServerProcess(...) as server`` kills a server still running at the end (a failed test leaves none)."""

    def __init__(self, study_file: str, out: str, workers: int = 2) -> None:
        self.args = [sys.executable, "-m", "lerobot_blindfold.serve.cli", f"--study={study_file}", f"--out={out}",
                     "--port=0", f"--workers={workers}"]
        self.out = Path(out)
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.kill()

    def start(self, timeout_s: float = 900.0) -> ServerProcess:  # a deadline for a loaded machine (LeRobot loads)
        info = self.out / "serve.json"
        info.unlink(missing_ok=True)
        self.log = open(self.out.parent / f"{self.out.name}.serve.log", "ab")
        self.proc = subprocess.Popen(self.args, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        while not info.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.proc.kill()  # past the deadline it may still be loading: leave no server behind
                raise RuntimeError(f"the server did not start (exit {self.proc.poll()}); see {self.log.name}")
            time.sleep(0.05)
        serve = json.loads(info.read_text())
        self.url = serve["url"]
        self.args = [a for a in self.args if not a.startswith("--port=")] + [f"--port={serve['port']}"]
        secret = json.loads((self.out / "secrets.json").read_text())
        self.join_token, self.organiser_token = secret["join_token"], secret["organiser_token"]
        while True:  # serve.json is written just before uvicorn listens: wait until it answers
            try:
                urllib.request.urlopen(f"{self.url}/", timeout=5).close()
                return self
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self.proc.kill()
                    raise RuntimeError(f"the server did not answer; see {self.log.name}") from None
                time.sleep(0.05)

    def stop(self, timeout_s: float = 600.0) -> int:
        """SIGTERM: uvicorn closes the connections, then the server appends the journal to the datasets."""
        self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(timeout_s)
        self.log.close()
        return code

    def kill(self) -> None:
        self.proc.kill()  # SIGKILL: no handler runs, no flush
        self.proc.wait(60)
        self.log.close()


def recorded(out: str | Path) -> dict[str, Counter]:
    """How often each episode name is in each dataset of a study (after the server stopped), checked against
    LeRobot's own counts (``info.json``, the parquet files)."""
    from lerobot_blindfold.record.journal import META_FILE, check_consistent

    found = {}
    for root in sorted((Path(out) / "data").iterdir()):
        if not root.is_dir() or root.name.startswith("."):
            continue
        rows = json.loads((root / "meta" / META_FILE).read_text())["episodes"]
        check_consistent(root, len(rows))
        found[root.name] = Counter(r["name"] for r in rows)
    return found
