"""The collection server's core: one study folder, its datasets, participants and live sessions, the threads
that do the work; and how to run it (uvicorn on a socket, or on a background thread for tests and scripts).

State on disk, under ``--out``: ``study.json`` (a restart must bring the same study), ``secrets.json`` and
``participants.json`` (``participants.py``) and ``data/<game>_<condition>/`` (the datasets, ``datasets.py``).
A participant's progress is not stored apart from the datasets: the next level is the first of their plan
(``assignment.py``) that no dataset row or journal entry holds, so a restart resumes everyone exactly and a
finished episode is never played twice. The HTTP routes are ``web.py``'s, the game protocol ``game.py``'s.

Threads: the event loop (uvicorn's) does the protocol; ``workers`` threads step, mask and encode the games
(NumPy and OpenCV let go of the GIL); one disk thread writes journal entries and participants in order (the
crash-safe points); one flush thread appends journaled episodes to the LeRobotDatasets while play goes on.
"""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from lerobot_blindfold.record.journal import DatasetBusyError, DatasetLock, atomic_write_json
from lerobot_blindfold.record.sources import make_source

from .assignment import plan_for
from .connections import ConnectionLimits, uvicorn_settings
from .datasets import StudyDatasets, env_config
from .game import Game, Session
from .participants import Invitation, Participant, Participants
from .protocol import TRANSPORT_MAX_BYTES
from .study import BEFORE_SETTING, IMAGE_FORMATS, StudyConfig
from .web import make_app

log = logging.getLogger("lerobot_blindfold.serve")


class StudyServer:
    """A study served from folder ``out``: ``open()`` (locks and loads it), ``app()``, ``close()`` (writes the
    journal into the datasets, lets go of the locks)."""

    def __init__(self, study: StudyConfig, out: str | Path, workers: int = 2, ack_timeout_s: float = 3.0,
                 limits: ConnectionLimits | None = None) -> None:
        self.study = study
        self.limits = limits or ConnectionLimits()
        self.out = Path(out)
        self.workers = workers
        self.ack_timeout_s = ack_timeout_s
        self.datasets = StudyDatasets(study, self.out)
        self.participants = Participants(self.out, study.participants)
        self.sessions: dict[int, Session] = {}
        self.sources = {g.game: make_source(env_config(study, g.game)) for g in study.games}
        self.ext = IMAGE_FORMATS[study.image_format]
        self.game = Game(self)
        self._lock: DatasetLock | None = None
        self._join_lock = asyncio.Lock()
        self._flushing: dict[str, asyncio.Future] = {}
        self.planned = {k: 0 for k in study.dataset_keys()}  # demonstrations per dataset, over all participants
        for index in range(study.participants):
            for ep in plan_for(study, index):
                self.planned[ep.dataset] += 1

    # -- lifetime -----------------------------------------------------------------------------------
    def open(self) -> StudyServer:
        """Lock the study folder, check or write its study.json, load the participants, open the datasets."""
        self.out.mkdir(parents=True, exist_ok=True)
        lock = DatasetLock(self.out)
        try:
            lock.__enter__()
        except DatasetBusyError:
            raise DatasetBusyError(f"{self.out} is served by another lerobot-blindfold-serve; stop it or choose "
                                   "another --out") from None
        self._lock = lock
        try:
            self._check_study()
            self.participants.load()
            self.datasets.open()
        except BaseException:
            self.close(flush=False)
            raise
        self.step_pool = ThreadPoolExecutor(self.workers, thread_name_prefix="serve-step")
        self.disk_pool = ThreadPoolExecutor(1, thread_name_prefix="serve-journal")  # the crash-safe points, in order
        self.flush_pool = ThreadPoolExecutor(1, thread_name_prefix="serve-flush")
        return self

    def close(self, flush: bool = True) -> None:
        """Append every journaled episode to the datasets, release the locks."""
        for pool in ("step_pool", "disk_pool", "flush_pool"):
            if hasattr(self, pool):
                getattr(self, pool).shutdown(wait=True)
        try:
            if flush:
                self.datasets.close()
            else:
                self.datasets.release()
        finally:
            for session in self.sessions.values():
                for player in session.players.values():
                    player.close()
            if self._lock is not None:
                self._lock.__exit__(None, None, None)
                self._lock = None

    def _check_study(self) -> None:
        path = self.out / "study.json"
        ours = self.study.to_dict()
        if not path.exists():
            atomic_write_json(path, ours)
            return
        theirs = json.loads(path.read_text())
        for key in sorted(set(ours) | set(theirs)):
            if key not in theirs and key in BEFORE_SETTING and ours[key] == BEFORE_SETTING[key]:
                continue  # written before the setting existed, and served as this value then
            if key not in theirs:
                raise ValueError(f"cannot serve {self.out}: its {path.name} was written before the study setting "
                                 f"{key!r} existed, and its plans may not follow {key}={ours[key]!r}; serve it "
                                 "with the version that began it, or choose another --out")
            if ours.get(key, "<missing>") != theirs.get(key, "<missing>"):
                raise ValueError(f"cannot serve {self.out}: the study's {key} is {ours.get(key, '<missing>')!r} "
                                 f"here but {theirs.get(key, '<missing>')!r} in {path}; serve the same study or "
                                 "choose another --out")

    def app(self) -> Any:
        return make_app(self)

    # -- work off the event loop --------------------------------------------------------------------
    async def cpu(self, fn: Callable, *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self.step_pool, fn, *args)

    async def disk(self, fn: Callable, *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self.disk_pool, fn, *args)

    def flush_soon(self, key: str | None = None) -> asyncio.Future:
        """Append journaled episodes in the background (one flush at a time; the game goes on meanwhile). A
        dataset with a flush already queued gets no second one."""
        if key in self._flushing:
            return self._flushing[key]
        future = asyncio.get_running_loop().run_in_executor(self.flush_pool, self.datasets.flush, key)
        self._flushing[key] = future

        def done(f: asyncio.Future) -> None:
            self._flushing.pop(key, None)
            if not f.cancelled() and f.exception() is not None:  # the journal keeps the episodes: say so, go on
                log.error("appending the journal of %s failed: %r", key or "every dataset", f.exception())

        future.add_done_callback(done)
        return future

    # -- participants -------------------------------------------------------------------------------
    async def enrol(self, invitation: Invitation | None = None) -> str | None:
        """A new participant's token, or None: the shared link has no place left, or ``invitation`` was used."""
        async with self._join_lock:
            added = self.participants.add(invitation)
            if added is None:
                return None
            await self.save_participants()  # durable before the link is handed out (and the invitation used)
            return added[0]

    async def issue_invitations(self, labels: list[str | None]) -> list[tuple[str, Invitation]]:
        """New personal invitations (``Participants.issue``), durable before their tokens are handed out."""
        async with self._join_lock:
            people = self.participants
            before = len(people.invitations)
            issued = people.issue(labels)
            try:
                await self.disk(people.save_invitations, people.invitations_snapshot())
            except BaseException:  # not on disk: never handed out, so not issued either
                for _, inv in issued:
                    people.invitation_by_hash.pop(inv.token_sha256, None)
                del people.invitations[before:]
                raise
            return issued

    async def save_participants(self) -> None:
        await self.disk(self.participants.save, self.participants.snapshot())  # writes run in order

    def session(self, p: Participant) -> Session:
        if p.index not in self.sessions:
            plan = plan_for(self.study, p.index)
            done = {i for i, ep in enumerate(plan) if self.datasets.done(ep.dataset, ep.name)}
            self.sessions[p.index] = Session(p, plan, done)
        return self.sessions[p.index]


# -- running it -------------------------------------------------------------------------------------
def uvicorn_config(app: Any, limits: ConnectionLimits) -> Any:
    """uvicorn's config for ``app``: its websocket library and limits, and ``limits`` (``connections.py``: the
    header deadline, the idle timeout and the caps on open connections)."""
    import uvicorn

    return uvicorn.Config(app, ws="websockets-sansio", ws_max_size=TRANSPORT_MAX_BYTES,
                          ws_ping_interval=20.0, ws_ping_timeout=20.0,  # a gone participant's socket closes
                          lifespan="off", log_level="warning",
                          access_log=False,  # access logs would hold every participant's token
                          timeout_graceful_shutdown=5, **uvicorn_settings(limits))


def bind(host: str, port: int, backlog: int = ConnectionLimits.backlog) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    return socket.create_server((host, port), family=family, backlog=backlog)


class ServerThread:
    """The server on a background thread of this process (tests, scripts): ``with ServerThread(...) as t``."""

    def __init__(self, study: StudyConfig, out: str | Path, host: str = "127.0.0.1", port: int = 0, **kw: Any) -> None:
        self.server = StudyServer(study, out, **kw)
        self.host, self.port = host, port
        self.thread: threading.Thread | None = None

    def __enter__(self) -> ServerThread:
        import uvicorn

        self.server.open()
        self.sock = bind(self.host, self.port, self.server.limits.backlog)
        self.port = self.sock.getsockname()[1]
        self.url = f"http://{self.host}:{self.port}"
        self.uvicorn = uvicorn.Server(uvicorn_config(self.server.app(), self.server.limits))
        self.thread = threading.Thread(target=self.uvicorn.run, kwargs={"sockets": [self.sock]}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.uvicorn.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the server thread did not start")
            time.sleep(0.01)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.thread is None:  # stopped already
            return
        self.uvicorn.should_exit = True
        self.thread.join(30)
        self.thread = None
        self.sock.close()
        self.server.close()
