"""The collection server SIGKILLed mid-study and started again on the same folder: every episode a participant
was told had ended is in the datasets exactly once, nothing is there twice, and every participant plays on to
the end of their plan (scripted participants over real websockets, the server a child process)."""

from __future__ import annotations

import asyncio
import json
import time
from collections import Counter
from pathlib import Path
from urllib.parse import urlsplit

from lerobot_blindfold.serve.assignment import plan_for
from lerobot_blindfold.serve.bot import BotsStalled, ServerProcess, make_bots, play, recorded
from lerobot_blindfold.serve.study import StudyConfig

STUDY = {
    "name": "kill", "participants": 3, "max_steps": 30, "flush_every": 2,  # some appended, some journaled at the kill
    "games": [{"game": "maze", "levels": "0:9", "repeats": 1}],
    "conditions": [{"name": "masked", "blindfold": {"type": "local_view"}},
                   {"name": "unmasked", "blindfold": {"type": "none"}}],
}


def test_a_sigkilled_server_loses_no_finished_episode_duplicates_none_and_everyone_resumes(tmp_path: Path) -> None:
    study_file = tmp_path / "study.json"
    study_file.write_text(json.dumps(STUDY))
    study = StudyConfig.from_dict(STUDY)
    out = tmp_path / "study"
    with ServerProcess(str(study_file), str(out)) as server:  # killed at the end if a check failed
        server.start()
        assert urlsplit(server.url).hostname == "127.0.0.1"  # bound to this machine only: nobody passed --host
        bots = make_bots(server.url, study, server.join_token, server.organiser_token, 3, think_s=0.005)
        before: list = []
        restarting = [False]

        async def kill_mid_study() -> None:
            deadline = time.monotonic() + 600  # a deadline for a loaded machine, not a speed check
            while sum(len(b.stats.ended) for b in bots) < 4 and time.monotonic() < deadline:
                await asyncio.sleep(0.02)
            await asyncio.sleep(0.05)  # mid-episode for someone, most likely
            restarting[0] = True  # loading LeRobot again may take long on a loaded machine: not a stall
            try:
                server.kill()
                before.extend(e for b in bots for e in b.stats.ended)
                await asyncio.to_thread(server.start)
            finally:
                restarting[0] = False

        async def go() -> list:
            # The bots stop when their plans are done; a hang fails within a minute, saying what each bot waits
            # for (and the server's stacks go to its log); a restart that fails ends the test at once.
            try:
                stats, _ = await asyncio.gather(play(bots, 900, stall_s=60,
                                                     paused=lambda: restarting[0] or server.busy()),
                                                kill_mid_study())
            except BotsStalled as err:
                raise BotsStalled(f"{err}\n{server.diagnose()}") from None
            return stats

        stats = asyncio.run(go())
        assert server.stop() == 0
    assert 4 <= len(before) < 18, "the kill was not mid-study"
    found = recorded(out)  # also checks each dataset against LeRobot's own counts
    have = Counter({(d, n): c for d, names in found.items() for n, c in names.items()})
    planned = Counter((ep.dataset, ep.name) for k in range(3) for ep in plan_for(study, k))
    assert have == planned  # every planned episode exactly once: none lost, none twice
    assert all(have[(d, n)] == 1 for d, n, kept in before if kept)
    for s in stats:
        assert s.finished and s.reconnects >= 1 and s.desyncs == 0 and s.errors == [], s
    ended_after = Counter((d, n) for s in stats for d, n, _ in s.ended)
    assert set(ended_after.values()) == {1}  # nobody was asked to play a finished level again
