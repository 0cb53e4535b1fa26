"""Load of the collection server: N simulated participants over loopback websockets, step round trip (key to frame).

One ``lerobot-blindfold-serve`` child process serves a maze study (masked / unmasked, 1000 levels spread over
every participant of the table); for each N, N new bots (``serve/bot.py``: the scripted experts, one key per
frame, a person's pause between frames) join and play it in this process. The round trip is a move sent to its
frame received, so it holds the server's step, blindfold, JPEG encode and both websocket hops. The table covers
``--seconds`` of play after a warm-up: it starts once every bot has its first frame (enrolled, consented, its
expert built) and ``--warmup`` seconds have passed, so N joins at once are not counted as steady load.
Then the server is stopped (SIGTERM: it appends the journal), and every episode a row's bots were told had
ended must be in the datasets exactly once, with nothing else of theirs there. ``--kill`` SIGKILLs and restarts
the server half way through each row: the same check, and every bot must have played on after the restart.
``--half-open K`` holds K half-open connections (``serve/half_open.py``: a request's headers never finished,
each reopened 1 s after the server closes it) from ``--half-open-from`` while the bots play, from the moment
every bot has its first frame; ``--nofile`` sets the server's descriptor limit (ulimit -n).

    .venv/bin/python benchmarks/serve_load.py                 # N = 1, 8, 32, 64
    .venv/bin/python benchmarks/serve_load.py --n 32 --kill
    .venv/bin/python benchmarks/serve_load.py --n 32 --half-open 400                 # from 127.0.0.2
    .venv/bin/python benchmarks/serve_load.py --n 32 --half-open 400 --half-open-from 127.0.0.1 --nofile 256
"""

from __future__ import annotations

import argparse
import asyncio
import json
import shutil
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from lerobot_blindfold.serve.assignment import plan_for
from lerobot_blindfold.serve.bot import ServerProcess, make_bots, play, recorded
from lerobot_blindfold.serve.half_open import HalfOpenConnections
from lerobot_blindfold.serve.study import StudyConfig


def study_dict(game: str, participants: int) -> dict:
    return {
        "name": "load", "participants": participants, "flush_every": 20,
        "games": [{"game": game, "levels": "0:1000", "repeats": 1}],
        "conditions": [{"name": "masked", "blindfold": {"type": "local_view"}},
                       {"name": "unmasked", "blindfold": {"type": "none"}}],
    }


def check(found: dict[str, Counter], ended: list[tuple[str, str, bool]], planned: set[tuple[str, str]]
          ) -> tuple[int, int, int]:
    """(episodes of ``planned`` in the datasets, confirmed episodes missing, episodes there twice or unconfirmed)."""
    want = Counter((d, n) for d, n, kept in ended if kept)
    have = Counter({(d, n): c for d, names in found.items() for n, c in names.items() if (d, n) in planned})
    missing = sum(1 for key in want if have[key] == 0)
    extra = sum(c - 1 for c in have.values() if c > 1) + sum(1 for key in have if key not in want)
    return sum(have.values()), missing, extra


def run(server: ServerProcess, study: StudyConfig, first: int, n: int, seconds: float, think_s: float,
        kill: bool, warmup: float, half_open: int = 0, sources: tuple[str, ...] = ()) -> dict:
    """N new participants (numbers first .. first + n - 1) play; their round trips after the warm-up, episodes."""
    bots = make_bots(server.url, study, server.join_token, server.organiser_token, n, think_s=think_s)
    steps_at_restart: list[int] = []
    start = time.monotonic()
    host, port = server.url.split("//", 1)[1].rsplit(":", 1)
    stranger = HalfOpenConnections(host, int(port), half_open, sources) if half_open else None

    async def attack_once_all_play() -> None:
        while not all(b.stats.first_frame_at for b in bots):
            await asyncio.sleep(0.05)
        stranger.__enter__()

    async def kill_and_restart() -> None:
        await asyncio.sleep(warmup + seconds / 2)
        server.kill()
        await asyncio.to_thread(server.start)  # same --out: the journal is replayed, the bots reconnect
        steps_at_restart.extend(b.stats.steps for b in bots)

    async def go() -> list:
        killer = asyncio.create_task(kill_and_restart()) if kill else None
        attacker = asyncio.create_task(attack_once_all_play()) if stranger else None
        stats = await play(bots, warmup + seconds)
        for task in (killer, attacker):
            if task is not None:
                await task
        return stats

    try:
        stats = asyncio.run(go())
    finally:
        held = stranger.stats.held if stranger else 0
        attack = stranger.stop() if stranger else None
    end = time.monotonic()
    ready = max([s.first_frame_at for s in stats if s.first_frame_at is not None] or [end])
    since = max(ready, start + warmup)
    rtt = np.array([ms for s in stats for ms, at in zip(s.rtt_ms, s.rtt_at) if at >= since] or [0.0])
    steps = sum(at >= since for s in stats for at in s.rtt_at)
    return {
        "n": n, "ready_s": ready - start, "steps": steps, "steps_per_s": steps / max(end - since, 1e-9),
        "p50": float(np.percentile(rtt, 50)),
        "p95": float(np.percentile(rtt, 95)), "p99": float(np.percentile(rtt, 99)), "max": float(rtt.max()),
        "ended": [e for s in stats for e in s.ended],
        "planned": {(ep.dataset, ep.name) for k in range(first, first + n) for ep in plan_for(study, k)},
        "desyncs": sum(s.desyncs for s in stats), "errors": sum(len(s.errors) for s in stats),
        # every participant played on after the restart (or had finished its plan before the kill)
        "resumed": None if not kill else all(s.steps > k or s.finished for s, k in zip(stats, steps_at_restart)),
        "attack": None if attack is None else {**vars(attack), "held": held},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[1, 8, 32, 64], help="concurrent participants")
    ap.add_argument("--seconds", type=float, default=20.0, help="how long the bots play per N (measured)")
    ap.add_argument("--warmup", type=float, default=5.0, help="seconds of play before the measured ones")
    ap.add_argument("--think-ms", type=float, default=150.0, help="mean pause between a frame and the next key")
    ap.add_argument("--game", default="maze", choices=["maze", "heist"])
    ap.add_argument("--workers", type=int, default=2, help="the server's step threads")
    ap.add_argument("--kill", action="store_true", help="SIGKILL and restart the server half way (N = --n)")
    ap.add_argument("--half-open", type=int, default=0, help="half-open connections held while the bots play")
    ap.add_argument("--half-open-from", default="127.0.0.2",
                    help="their source addresses, comma-separated (127.0.0.1 is the proxy uvicorn trusts)")
    ap.add_argument("--nofile", type=int, default=None, help="the server's descriptor limit (ulimit -n)")
    args = ap.parse_args()
    sources = tuple(a.strip() for a in args.half_open_from.split(",") if a.strip())
    tmp = Path(tempfile.mkdtemp(prefix="serve_load_"))
    print(f"{args.game}, think {args.think_ms:.0f} ms (uniform x0.5..1.5), {args.seconds:.0f} s per row, "
          f"{args.workers} server threads" + (f", ulimit -n {args.nofile}" if args.nofile else "")
          + (f", {args.half_open} half-open connections from {', '.join(sources)}" if args.half_open else ""))
    attack_cols = " half-open: opened | refused (503) | timed out | held at most |" if args.half_open else ""
    print("| N | all playing after (s) | steps | steps/s | RTT p50 (ms) | p95 | p99 | max | episodes ended | in datasets | lost | "
          "duplicated | desyncs | errors |" + (" all resumed |" if args.kill else "") + attack_cols)
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
          + (" --- |" if args.kill else "") + (" ---: |" * 4 if args.half_open else ""))
    study_file = tmp / "study.json"
    study_file.write_text(json.dumps(study_dict(args.game, max(sum(args.n), 2))))
    study = StudyConfig.from_dict(study_dict(args.game, max(sum(args.n), 2)))
    out = tmp / "study"
    rows = []
    try:
        server = ServerProcess(str(study_file), str(out), workers=args.workers, nofile=args.nofile).start()
        for n in args.n:
            rows.append(run(server, study, sum(r["n"] for r in rows), n, args.seconds, args.think_ms / 1000,
                            args.kill, args.warmup, args.half_open, sources))
        code = server.stop()
        found = recorded(out)
        for r in rows:
            in_data, missing, extra = check(found, r["ended"], r["planned"])
            print(f"| {r['n']} | {r['ready_s']:.1f} | {r['steps']} | {r['steps_per_s']:.0f} | {r['p50']:.1f} | {r['p95']:.1f} | "
                  f"{r['p99']:.1f} | {r['max']:.0f} | {len(r['ended'])} | {in_data} | {missing} | {extra} | "
                  f"{r['desyncs']} | {r['errors']} |" + (f" {r['resumed']} |" if args.kill else "")
                  + (" {opened} | {refused} | {timed_out} | {max_held} |".format(**r["attack"]) if r["attack"] else ""),
                  flush=True)
        log = server.log_path.read_text(errors="replace")
        print(f"server exit code after SIGTERM: {code}; its log: {len(log)} bytes, "
              f"{log.count('Too many open files')} 'Too many open files', "
              f"{log.count('out of system resource')} accept errors, {log.count('refused connections')} "
              "lines of refused connections")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
