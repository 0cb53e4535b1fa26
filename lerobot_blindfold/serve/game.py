"""The game over a participant's websocket: one session per participant, its state machine and its episodes.

A session's state is derived, never stored apart: ``consent`` until they consented to the study's version,
``ready`` between levels, ``playing`` / ``ending`` while an episode is in play (``ending``: its last frame is on
screen and the browser's acknowledgement, which brings that step's latency, is awaited), ``finished`` when no
planned episode is left. A message the state does not expect is out of turn: an error, and the session goes on.

An episode is finished when its journal entry is on disk (``datasets.py``); only then is the browser told that
it ended. The episode in play lives in memory: a closed tab comes back to the same step, a killed server replays
it from its first frame. One tab plays at a time: a second one takes over and the first is closed with 4001.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections import Counter
from dataclasses import asdict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

from starlette.websockets import WebSocket, WebSocketDisconnect

from lerobot_blindfold.envs.configs import game_blindfold

from .assignment import PlannedEpisode
from .participants import Invitation, Participant, now
from .player import Player
from .protocol import MOVES, ProtocolError, RateLimit, action_of, pack_frame, parse

if TYPE_CHECKING:
    from .datasets import StudyDatasets
    from .participants import Participants
    from .study import StudyConfig

log = logging.getLogger("lerobot_blindfold.serve")
MIME = {".jpg": "image/jpeg", ".png": "image/png", ".webp": "image/webp"}
# What each state accepts; anything else is out of turn.
EXPECTS = {"consent": ("consent",), "ready": ("next",), "playing": ("move", "redo", "skip"), "ending": ("ack",),
           "finished": ()}
CLOSE_TAKEN_OVER = 4001
CLOSE_INTERNAL_ERROR = 1011  # RFC 6455: the server met a condition it did not expect
TOO_MANY = "too many messages; slow down"


class Session:
    """One participant's live state: their plan, the episode in play, the websocket that drives it."""

    def __init__(self, participant: Participant, plan: list[PlannedEpisode], done: set[int]) -> None:
        self.participant = participant
        self.plan = plan
        self.done = done  # plan indices a dataset row or journal entry holds (kept or not)
        # (position, size) of each episode in its (game, condition) block, for the participant's "level k of n"
        sizes, seen = Counter(ep.dataset for ep in plan), Counter()
        self.blocks: list[tuple[int, int]] = []
        for ep in plan:
            self.blocks.append((seen[ep.dataset], sizes[ep.dataset]))
            seen[ep.dataset] += 1
        self.lock = asyncio.Lock()  # one message at a time per participant, whichever tab it came from
        self.ws: WebSocket | None = None
        self.players: dict[str, Player] = {}  # one env per (game, condition), reused across its levels
        self.current: int | None = None  # plan index of the episode in play
        self.seq = 0  # number of the frame on screen; a key must name it
        self.redos = 0
        self.started = 0.0
        self.started_at = ""
        self.limit = RateLimit()
        self.ack_task: asyncio.Task | None = None

    @property
    def player(self) -> Player:
        return self.players[self.plan[self.current].dataset]

    def next_index(self) -> int | None:
        return next((i for i in range(len(self.plan)) if i not in self.done), None)

    def progress(self) -> dict[str, int]:
        return {"done": len(self.done), "total": len(self.plan)}


class StudyHost(Protocol):
    """What the game protocol, the web routes (``web.py``) and the organiser's page (``organiser.py``) use of the
    server (``server.StudyServer``). A Protocol here, so that they need not import the server that imports them."""

    study: StudyConfig
    datasets: StudyDatasets
    participants: Participants
    sources: dict[str, Any]
    planned: dict[str, int]
    ext: str
    ack_timeout_s: float
    game: Game

    async def cpu(self, fn: Callable, *args: Any) -> Any: ...
    async def disk(self, fn: Callable, *args: Any) -> Any: ...
    def flush_soon(self, key: str | None = None) -> asyncio.Future: ...
    async def enrol(self, invitation: Invitation | None = None) -> str | None: ...
    async def issue_invitations(self, labels: list[str | None]) -> list[tuple[str, Invitation]]: ...
    async def save_participants(self) -> None: ...
    def session(self, p: Participant) -> Session: ...


class Game:
    """The protocol (``protocol.py``) as the server plays it, for every session of a ``StudyServer``."""

    def __init__(self, server: StudyHost) -> None:
        self.server = server
        self.study = server.study
        self.mime = MIME[server.ext]

    # -- the connection -----------------------------------------------------------------------------
    async def connection(self, ws: WebSocket, p: Participant) -> None:
        """Serve one accepted websocket of participant ``p`` until it closes or another tab takes over."""
        s = self.server.session(p)
        async with s.lock:
            if s.ws is not None:  # one tab per participant: the newest one plays
                old = s.ws
                try:
                    await old.close(code=CLOSE_TAKEN_OVER, reason="opened in another tab")
                except Exception:  # noqa: BLE001  (it may be gone already)
                    pass
            s.ws = ws
            await self._hello(s)
        owed: asyncio.Task | None = None  # the refusal to say once the second is over (see _say_refused)
        try:
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                if not s.limit.allow():
                    if s.limit.should_say():
                        await _send(ws, {"type": "error", "error": TOO_MANY})
                    elif owed is None or owed.done():  # answered within a second, whatever follows
                        owed = asyncio.create_task(self._say_refused(s, ws))
                    continue
                try:
                    if message.get("text") is None:
                        raise ProtocolError("binary messages are not accepted; send JSON text")
                    msg = parse(message["text"])
                    async with s.lock:
                        if s.ws is not ws:
                            break  # another tab took over
                        await self._handle(s, msg)
                except ProtocolError as err:
                    await _send(ws, {"type": "error", "error": str(err)})
        except WebSocketDisconnect:
            pass
        except Exception:  # noqa: BLE001  (a bug or a dead socket must not take the server down: log it)
            log.exception("participant %s: connection failed", p.pid)
            try:  # a close frame, not a dropped connection: the page reconnects and the session resumes
                await ws.close(code=CLOSE_INTERNAL_ERROR)
            except Exception:  # noqa: BLE001  (the socket is gone already)
                pass
        finally:
            if owed is not None:
                owed.cancel()
            async with s.lock:
                if s.ws is ws:
                    s.ws = None
                    if s.current is not None and s.player.done:  # its last frame went out: keep the episode
                        await self._finish(s)

    async def _say_refused(self, s: Session, ws: WebSocket) -> None:
        """A message refused without a word (within a second of the last refusal said) is answered when that
        second is over: a page or a script waits for the answer to its one message in flight, and a message
        eaten in silence would leave it waiting for ever. A flood still gets at most one error a second."""
        while True:
            await asyncio.sleep(s.limit.next_say_in())
            async with s.lock:
                if s.ws is not ws:
                    return
                if s.limit.should_say():
                    try:
                        await _send(ws, {"type": "error", "error": TOO_MANY})
                    except Exception:  # noqa: BLE001  (closed meanwhile: nobody is waiting any more)
                        pass
                    return

    def state(self, s: Session) -> str:
        consent = s.participant.consent
        if consent is None or consent.get("version") != self.study.consent_version:
            return "consent"
        if s.current is not None:
            return "ending" if s.player.done else "playing"
        return "ready" if s.next_index() is not None else "finished"

    def _block(self, s: Session, index: int) -> dict[str, Any]:
        """Where ``index`` sits in its (game, condition) block, and what the participant is told about it."""
        ep = s.plan[index]
        cond = self.study.condition(ep.condition)
        position, size = s.blocks[index]
        return {"game": ep.game, "condition": ep.condition, "masked": cond.masked, "instructions": cond.text(),
                "episode": index, "block_done": position, "block_total": size}

    async def _hello(self, s: Session) -> None:
        state, nxt = self.state(s), s.next_index()
        await _send(s.ws, {
            "type": "hello", "pid": s.participant.pid, "state": state, "consent_version": self.study.consent_version,
            "progress": s.progress(), "next": None if nxt is None else self._block(s, nxt),
            "moves": {g.game: sorted(MOVES[g.game]) for g in self.study.games},
        })
        if state in ("playing", "ending"):  # a tab closed mid-episode: show where they were
            await self._send_frame(s)

    # -- messages -----------------------------------------------------------------------------------
    async def _handle(self, s: Session, msg: dict[str, Any]) -> None:
        state, kind = self.state(s), msg["type"]
        if kind not in EXPECTS[state]:
            want = " or ".join(repr(k) for k in EXPECTS[state]) or "nothing (the study is finished)"
            raise ProtocolError(f"{kind!r} is out of turn: the session is {state!r} and expects {want}")
        if "seq" in msg and msg["seq"] != s.seq:  # a key pressed on a frame no longer on screen
            raise ProtocolError(f"out of turn: {kind!r} on frame {msg['seq']} but frame {s.seq} is on screen")
        if kind == "consent":
            if msg["version"] != self.study.consent_version:
                raise ProtocolError(f"consent to version {msg['version'][:40]!r} refused; this study's consent "
                                    f"version is {self.study.consent_version!r}")
            s.participant.consent = {"version": self.study.consent_version, "at": now()}
            await self.server.save_participants()  # durable before the first level starts
            await self._hello(s)
        elif kind == "next":
            await self._start(s, s.next_index())
        elif kind == "move":
            player = s.player
            action = action_of(player.source.game, msg["move"])
            player.set_latency(len(player.frames) - 1, msg["lat"])  # the previous step's key-to-frame time
            await self.server.cpu(player.step, action)
            s.seq += 1
            await self._send_frame(s)
            if player.done:  # the acknowledgement brings the last step's latency; don't wait for it for ever
                s.ack_task = asyncio.create_task(self._ack_timeout(s, s.seq))
        elif kind == "redo":  # Backspace: the same level from its first frame
            s.redos += 1
            await self.server.cpu(s.player.start, s.plan[s.current].spec)
            s.seq += 1
            await self._send_frame(s)
        elif kind == "skip":  # Enter: nothing kept, logged as not kept (as the recorder's SKIP)
            ep = s.plan[s.current]
            row = {**self._row(s), "skipped": True}
            await self.server.disk(self.server.datasets.discard, ep.dataset, row)
            self.server.datasets.note(ep.dataset, row, kept=False)
            await self._ended(s, {"skipped": True, "kept": False, "success": False})
        elif kind == "ack":
            s.player.set_latency(len(s.player.frames) - 1, msg["lat"])
            await self._finish(s)

    async def _start(self, s: Session, index: int) -> None:
        ep = s.plan[index]
        if ep.dataset not in s.players:
            blindfold = game_blindfold(self.study.condition(ep.condition).blindfold_config(), ep.game)
            s.players[ep.dataset] = await self.server.cpu(
                Player, self.server.sources[ep.game], blindfold.pipeline(ep.game),
                self.study.steps_limit(ep.game), self.study.image_format, self.study.image_quality)
        s.current, s.redos = index, 0
        s.started, s.started_at = time.monotonic(), now()
        await self.server.cpu(s.player.start, ep.spec)
        s.seq += 1
        await self._send_frame(s)

    async def _send_frame(self, s: Session) -> None:
        """The blindfolded view as an image, with what the page shows around it (no level, no seed, no map)."""
        player = s.player
        header = {"type": "frame", "seq": s.seq, "step": len(player.frames), "limit": player.max_steps,
                  "done": player.done, "success": player.success if player.done else None,
                  "mime": self.mime, "progress": s.progress(), **self._block(s, s.current)}
        if s.ws is not None:
            await s.ws.send_bytes(pack_frame(header, player.image))

    async def _ack_timeout(self, s: Session, seq: int) -> None:
        await asyncio.sleep(self.server.ack_timeout_s)
        async with s.lock:
            if s.current is not None and s.player.done and s.seq == seq:
                await self._finish(s)

    # -- the end of an episode ----------------------------------------------------------------------
    def _row(self, s: Session) -> dict[str, Any]:
        """The episode's row in meta/blindfold.json (and, while journaled, in its journal entry)."""
        ep, player = s.plan[s.current], s.player
        cond = self.study.condition(ep.condition)
        bf = cond.blindfold_config()
        return {
            "task": ep.level, "repeat": ep.repeat, "seed": ep.seed, "name": ep.name, "success": player.success,
            "length": len(player.frames), "return": player.total, "game": ep.game, "level": ep.level,
            "participant": s.participant.pid, "condition": ep.condition, "masked": cond.masked,
            "blindfold": {"type": bf.type, **json.loads(json.dumps(asdict(bf)))},
            "consent_version": s.participant.consent["version"], "order": s.current, "redos": s.redos,
            "latency_ms": player.latency_summary(), **(player.exploration() if player.frames else {}),
            "started_at": s.started_at, "seconds": round(time.monotonic() - s.started, 3),
        }

    async def _finish(self, s: Session) -> None:
        """The episode's last frame was shown: journal it (or log it as not kept), then tell the participant."""
        if s.ack_task is not None and s.ack_task is not asyncio.current_task():
            s.ack_task.cancel()
        s.ack_task = None
        ep, player = s.plan[s.current], s.player
        row = self._row(s)
        kept = player.success or self.study.keep_failed
        datasets = self.server.datasets
        if datasets.done(ep.dataset, ep.name):  # cannot happen (plans never share a name): refuse loudly
            raise RuntimeError(f"episode {ep.name} of {ep.dataset} is recorded already; it is never kept twice")
        if kept:  # the frames are stacked in the disk thread too; the session's lock keeps the player still
            await self.server.disk(lambda: datasets.add(ep.dataset, ep.name, player.arrays(), row))
        else:
            await self.server.disk(datasets.discard, ep.dataset, row)
        datasets.note(ep.dataset, row, kept)  # on the event loop: the organiser's page reads these rows
        if kept and datasets.journaled(ep.dataset) >= self.study.flush_every:
            self.server.flush_soon(ep.dataset)
        await self._ended(s, {"skipped": False, "kept": kept, "success": player.success})

    async def _ended(self, s: Session, outcome: dict[str, Any]) -> None:
        index, s.current = s.current, None
        s.done.add(index)
        if s.ws is None:
            return
        nxt = s.next_index()
        await _send(s.ws, {"type": "episode_end", "episode": index, **outcome, "progress": s.progress(),
                           "next": None if nxt is None else self._block(s, nxt)})


async def _send(ws: WebSocket | None, obj: dict[str, Any]) -> None:
    if ws is not None:
        await ws.send_text(json.dumps(obj, separators=(",", ":")))
