"""No connection can starve the collection server (``serve/connections.py``), attacked as a stranger would:
connections that never finish their headers (or trickle a byte now and then) are closed after the header
deadline; one address holds at most its share of plain-HTTP connections while everyone else plays on; and
under a 256-descriptor limit, 400 held connections leave the participants' journal its descriptors."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

from serve_helpers import Client, enrol, make_study, status

from lerobot_blindfold.serve.assignment import plan_for
from lerobot_blindfold.serve.bot import ServerProcess, make_bots, play
from lerobot_blindfold.serve.connections import FILES_MARGIN, ConnectionLimits
from lerobot_blindfold.serve.half_open import HalfOpenConnections
from lerobot_blindfold.serve.server import ServerThread
from lerobot_blindfold.serve.study import StudyConfig

DEADLINE_S = 120  # for a loaded machine: the server's header deadline is ConnectionLimits().header_timeout_s


def test_a_connection_that_never_finishes_its_headers_is_closed_and_a_trickle_does_not_keep_it(tmp_path) -> None:
    with ServerThread(make_study(), tmp_path / "s") as srv:
        trickle = socket.create_connection(("127.0.0.1", srv.port))
        trickle.sendall(b"GET / HTTP/1.1\r\n")
        kept_open = threading.Event()

        def dribble() -> None:  # one more header byte every 0.5 s: resets uvicorn's keep-alive timer each time
            try:
                for _ in range(int(DEADLINE_S / 0.5)):
                    trickle.sendall(b"X")
                    time.sleep(0.5)
                kept_open.set()
            except OSError:  # closed by the server
                pass

        thread = threading.Thread(target=dribble, daemon=True)
        thread.start()
        with HalfOpenConnections("127.0.0.1", srv.port, 5, reopen_s=None) as stranger:
            assert stranger.wait_settled(DEADLINE_S), stranger.stats  # every one closed by the server
            assert stranger.stats.timed_out == 5 and stranger.stats.refused == 0
        thread.join(DEADLINE_S + 10)
        assert not kept_open.is_set()
        trickle.close()
        assert status(f"{srv.url}/") == 200  # and the server answers as before


def test_one_address_holds_at_most_its_share_and_everyone_else_plays_on(tmp_path) -> None:
    share = ConnectionLimits().max_per_address
    with ServerThread(make_study(), tmp_path / "s") as srv:
        with HalfOpenConnections("127.0.0.1", srv.port, share + 8, sources=("127.0.0.2",), reopen_s=None) as one:
            # while that address holds its share: another address's request is answered, and a participant
            # (here from 127.0.0.1, as behind the reverse proxy uvicorn trusts) joins and plays
            other = socket.create_connection(("127.0.0.1", srv.port), source_address=("127.0.0.3", 0))
            other.sendall(b"GET / HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            assert other.recv(64).startswith(b"HTTP/1.1 200")
            other.close()
            c = Client(srv, enrol(srv))
            header, _ = c.start()
            header, _ = c.play(header, ["up"])
            assert header["step"] == 1
            assert one.wait_settled(DEADLINE_S), one.stats
        # the ones past the share were refused at once with a 503, the others closed at the header deadline
        assert (one.stats.refused, one.stats.timed_out) == (8, share), one.stats
        assert all(a.startswith(b"HTTP/1.1 503") for a in one.answers if a)


def test_held_connections_under_a_low_descriptor_limit_leave_the_journal_its_descriptors(tmp_path) -> None:
    """The probe's attack: 400 connections whose headers never finish, held (reopened whenever closed) while
    participants play, against a server whose descriptor limit is 256. Every episode is journaled, nothing
    fails for want of a descriptor, a new request is answered at once (a 503 while the server is full), and the
    descriptors the server holds (sampled) never reach into the margin kept for the datasets' files."""
    study = {**make_study().to_dict(), "participants": 2, "max_steps": 30}
    study_file = tmp_path / "study.json"
    study_file.write_text(json.dumps(study))
    planned = sum(len(plan_for(StudyConfig.from_dict(study), k)) for k in range(2))
    with ServerProcess(str(study_file), str(tmp_path / "study"), nofile=256) as server:
        server.start()
        bots = make_bots(server.url, StudyConfig.from_dict(study), server.join_token, server.organiser_token, 2,
                         think_s=1.0)  # slow until the attack holds its connections, then quick
        port = int(server.url.rsplit(":", 1)[1])
        stranger = HalfOpenConnections("127.0.0.1", port, 400, reopen_s=0.2)  # 127.0.0.1: no per-address cap
        answered: list[int] = []

        async def attack_while_they_play() -> None:
            while not all(b.stats.first_frame_at for b in bots):  # both are playing
                await asyncio.sleep(0.05)
            stranger.__enter__()
            while stranger.stats.opened < 400:
                await asyncio.sleep(0.05)
            for _ in range(3):
                answered.append(await asyncio.to_thread(_answer, f"{server.url}/"))
            for b in bots:
                b.think_s = 0.02

        async def go() -> list:
            stats, _ = await asyncio.gather(play(bots, 600), attack_while_they_play())
            return stats

        peak = DescriptorPeak(server.proc.pid)
        try:
            with peak:
                stats = asyncio.run(go())
        finally:
            stranger.stop()
        # connections (held and being refused) stay below the limit less the files' margin; a CI run once saw
        # EMFILE when refusals in flight were under-counted (two accept batches kept where three can be open)
        assert 0 < peak.max <= 256 - FILES_MARGIN, peak.max
        assert stranger.stats.refused > 0, stranger.stats  # the cap closed the excess as they came
        assert set(answered) <= {200, 503}, answered
        for s in stats:
            assert s.finished and s.errors == [] and all(kept for _, _, kept in s.ended), s
        assert server.stop() == 0
    log = server.log_path.read_text()
    assert "Too many open files" not in log and "out of system resource" not in log, log[-3000:]
    assert log.count("refused connections") <= 60  # summed up every 10 s, not one line per connection
    rows = [json.loads((tmp_path / "study" / "data" / k / "meta" / "blindfold.json").read_text())["episodes"]
            for k in ("maze_masked", "maze_unmasked")]
    assert sum(len(r) for r in rows) == sum(len(s.ended) for s in stats) == planned  # none lost, none twice


class DescriptorPeak:
    """The most descriptors a process held, sampled from /proc every millisecond in a thread, while in ``with``."""

    def __init__(self, pid: int) -> None:
        self.fd_dir, self.max = Path(f"/proc/{pid}/fd"), 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def __enter__(self) -> DescriptorPeak:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _sample(self) -> None:
        while not self._stop.wait(0.001):
            try:
                self.max = max(self.max, len(os.listdir(self.fd_dir)))
            except OSError:  # the server exited
                return


def _answer(url: str) -> int:
    """The status of a GET, or 0 when no answer came within 30 s (a starved server)."""
    try:
        return status_within(url, 30)
    except OSError:
        return 0


def status_within(url: str, timeout_s: float) -> int:
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as r:
            return r.status
    except urllib.error.HTTPError as err:
        return err.code
