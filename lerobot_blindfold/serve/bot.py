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
import os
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

from lerobot_blindfold.envs.configs import game_blindfold
from lerobot_blindfold.experts.config import BlindfoldedExpertConfig, InformedExpertConfig
from lerobot_blindfold.record.sources import make_source

from .assignment import PlannedEpisode, plan_for
from .datasets import env_config
from .protocol import MESSAGE_BURST, MESSAGE_RATE, MOVES, RateLimit, unpack_frame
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
    rtt_at: list[float] = field(default_factory=list)  # when each round trip ended (time.monotonic())
    first_frame_at: float | None = None  # when the bot's first frame came (it had joined, consented, started)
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
        self.blindfold = game_blindfold(study.condition(condition).blindfold_config(), game).pipeline(game)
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
        # The server refuses a participant's messages above MESSAGE_RATE a second (bursts: MESSAGE_BURST); no
        # person types that fast, but a bot with a small think_s would, so it keeps well under that limit.
        self.pace = RateLimit(0.8 * MESSAGE_RATE, 0.5 * MESSAGE_BURST)
        self.name = f"bot {seed}"
        self.progress_at = time.monotonic()  # when this bot last heard from the server (or connected)
        self.waiting = "its first connection"  # what it is waiting for now, for a stall's message
        self.last_heard = "nothing"

    def _progress(self, heard: str, waiting: str) -> None:
        self.progress_at, self.last_heard, self.waiting = time.monotonic(), heard, waiting

    def describe(self) -> str:
        pid = self.pid or "(no pid yet)"
        return (f"{self.name} {pid} (connection {self.connection}, {len(self.stats.ended)} episodes ended, "
                f"{self.stats.reconnects} reconnects, errors {self.stats.errors[-3:]}) waits for {self.waiting}; "
                f"last heard {self.last_heard} {time.monotonic() - self.progress_at:.0f} s ago")

    async def run(self, until: float) -> BotStats:
        """Play until the plan is done, ``max_episodes`` ended, or the monotonic clock passes ``until``;
        reconnect whenever the connection drops (a closed tab, a restarted server)."""
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed, InvalidHandshake

        while time.monotonic() < until and not self._stop():
            self.connection += 1
            self.waiting = f"connection {self.connection} to open ({self.ws_url.split('/ws/')[0]})"
            try:
                async with connect(self.ws_url, max_size=2**22, open_timeout=10) as ws:
                    self._progress(f"connection {self.connection} opened", "the server's hello")
                    if await self._play(ws, until) == "dropped":
                        self.stats.reconnects += 1
            except (ConnectionClosed, InvalidHandshake, OSError, TimeoutError) as err:
                self.stats.reconnects += 1
                self.waiting = f"a reconnect (connection {self.connection} ended: {err!r})"
                await asyncio.sleep(0.2)
        self.waiting = "nothing (done)"
        return self.stats

    def _stop(self) -> bool:
        return self.stats.finished or (self.max_episodes is not None and len(self.stats.ended) >= self.max_episodes)

    async def _send(self, ws: Any, obj: dict[str, Any], paced: bool = False) -> None:
        if not paced:
            await self._pace()
        self.waiting = f"the server's answer to {obj}"
        await ws.send(json.dumps(obj))

    async def _pace(self) -> None:
        """Wait until one more message keeps this bot under the server's rate limit."""
        while not self.pace.allow():
            await asyncio.sleep((1.0 - self.pace.tokens) / self.pace.rate)

    async def _play(self, ws: Any, until: float) -> str:
        async for data in ws:
            if isinstance(data, str):
                m = json.loads(data)
                self._progress(f"{m['type']} {data[:120]}", "its own next message")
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
            self._progress(f"frame seq={header['seq']} episode={header['episode']} step={header['step']} "
                           f"done={header['done']}", "its own next message")
            self.last_rtt = None
            if self.stats.first_frame_at is None:
                self.stats.first_frame_at = time.monotonic()
            if self.pending is not None and self.pending[2] == self.connection:  # not across a reconnect
                self.last_rtt = (time.perf_counter() - self.pending[0]) * 1000
                self.stats.rtt_ms.append(self.last_rtt)
                self.stats.rtt_at.append(time.monotonic())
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
            await self._pace()  # before the clock starts: the round trip is the server's time, not the pacing
            self.pending = (time.perf_counter(), action, self.connection)
            self.stats.steps += 1
            await self._send(ws, {"type": "move", "move": move, "seq": header["seq"], "lat": self.last_rtt},
                             paced=True)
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


class BotsStalled(AssertionError):
    """No bot heard from the server for ``stall_s``: a hang, said at once, with what each bot waits for."""


async def play(bots: list[SimulatedParticipant], duration_s: float, stall_s: float | None = 60.0,
               paused: Any = None) -> list[BotStats]:
    """Run every bot until its plan is done or ``duration_s`` passed. Fails with ``BotsStalled`` (naming what
    each bot waits for) once no unfinished bot has heard from the server for ``stall_s`` seconds; the stall
    clock stands still while ``paused()`` is true (a server being restarted, or busy: see
    ``ServerProcess.busy``) and while this process is busy or starved of CPU (a loaded machine is slow, not
    hung)."""
    until = time.monotonic() + duration_s
    tasks = [asyncio.create_task(b.run(until)) for b in bots]
    try:
        if stall_s is None:
            return list(await asyncio.gather(*tasks))
        everyone = asyncio.gather(*tasks)
        tick, cpu, heard, idle = time.monotonic(), time.process_time(), 0.0, 0.0
        while True:
            done, _ = await asyncio.wait([everyone], timeout=1.0)
            if done:
                return list(everyone.result())
            now, cpu_now = time.monotonic(), time.process_time()
            # This process starved of CPU (a late tick) or busy (the bots' mirrors and experts): not a hang.
            working = now - tick > 2.0 or cpu_now - cpu > 0.2
            latest = max(b.progress_at for b in bots)
            if latest > heard or working or (paused is not None and paused()):
                idle = 0.0
            else:
                idle += now - tick
            tick, cpu, heard = now, cpu_now, latest
            if idle > stall_s:
                raise BotsStalled(f"no bot heard from the server for {idle:.0f} s, and neither it nor the bots "
                                  "worked meanwhile:\n  " + "\n  ".join(b.describe() for b in bots))
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


# -- a server in a child process (the load benchmark, the kill test) ---------------------------------
class ServerProcess:
    """``lerobot-blindfold-serve`` as a child process on a free loopback port; ``kill()`` is SIGKILL. A restart
    (``start()`` again) listens on the same port, so the bots' links stay valid, as a restarted study's would.
    ``with ServerProcess(...) as server`` kills a server still running at the end (a failed test leaves none)."""

    def __init__(self, study_file: str, out: str, workers: int = 2, nofile: int | None = None) -> None:
        self.args = [sys.executable, "-m", "lerobot_blindfold.serve.cli", f"--study={study_file}", f"--out={out}",
                     "--port=0", f"--workers={workers}"]
        self.out = Path(out)
        self.nofile = nofile  # the server's descriptor limit (ulimit -n); None: this process's
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.kill()

    def start(self, timeout_s: float = 900.0) -> ServerProcess:  # a deadline for a loaded machine (LeRobot loads)
        info = self.out / "serve.json"
        info.unlink(missing_ok=True)
        self.log_path = self.out.parent / f"{self.out.name}.serve.log"
        self.log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(self.args, stdout=self.log, stderr=subprocess.STDOUT,
                                     preexec_fn=None if self.nofile is None else self._limit_descriptors)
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

    def _limit_descriptors(self) -> None:  # in the child, before it runs the server
        import resource

        resource.setrlimit(resource.RLIMIT_NOFILE, (self.nofile, resource.getrlimit(resource.RLIMIT_NOFILE)[1]))

    def stop(self, timeout_s: float = 600.0) -> int:
        """SIGTERM: uvicorn closes the connections, then the server appends the journal to the datasets."""
        self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(timeout_s)
        self.log.close()
        return code

    def busy(self) -> bool:
        """Whether the server worked since the last call: used CPU, or has a thread that runs or waits for a
        CPU (Linux's /proc; elsewhere always False). A hung server sleeps in every thread."""
        try:
            tasks = Path(f"/proc/{self.proc.pid}/task")
            states, cpu = [], 0
            for t in tasks.iterdir():
                fields = (t / "stat").read_text().rsplit(")", 1)[1].split()
                states.append(fields[0])
                cpu += int(fields[11]) + int(fields[12])  # utime + stime, in clock ticks
        except (OSError, IndexError, ValueError, AttributeError):
            return False
        used, self._cpu_ticks = cpu - getattr(self, "_cpu_ticks", cpu), cpu
        return "R" in states or used > 0.02 * os.sysconf("SC_CLK_TCK")

    def diagnose(self, tail_chars: int = 12000) -> str:
        """The server's own account of a hang: SIGUSR1 makes it write its threads, tasks and sessions to its log
        (``cli.py``); the end of that log."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGUSR1)
            time.sleep(1.0)
        state = "running" if self.proc is not None and self.proc.poll() is None else f"exited {self.proc.poll()}"
        text = self.log_path.read_bytes()[-tail_chars:].decode(errors="replace")
        return f"server pid {self.proc.pid} ({state}), url {self.url}; end of {self.log_path}:\n{text}"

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
