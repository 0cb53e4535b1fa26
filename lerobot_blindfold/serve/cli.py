"""``lerobot-blindfold-serve``: run a study's collection server.

    lerobot-blindfold-serve --study=demo --out=studies/demo            # 127.0.0.1:8000
    lerobot-blindfold-serve --study=my_study.yaml --out=studies/pilot --host=0.0.0.0 --port=8443

It prints the shared recruitment link (participants join there, unless the study's ``recruitment_link`` is
false) and the organiser's link (its page issues personal single-use invitations), and keeps serving until
Ctrl-C / SIGTERM, then writes every journaled episode into the datasets. Rerun the same command to continue a
study (after a crash too). Plain HTTP: outside this machine, put it behind a TLS reverse proxy and pass
``--public-url`` so the printed links are the proxy's.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import os
import signal
import sys
from pathlib import Path

from lerobot_blindfold.record.journal import DatasetBusyError, atomic_write_json


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lerobot-blindfold-serve", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--study", default="demo", help="a preset (demo, paper) or a study YAML/JSON file")
    ap.add_argument("--out", required=True, type=Path, help="the study's folder: datasets, participants, tokens")
    ap.add_argument("--host", default="127.0.0.1", help="address to bind (default: this machine only)")
    ap.add_argument("--port", type=int, default=8000, help="0 picks a free port (written to <out>/serve.json)")
    ap.add_argument("--workers", type=int, default=2, help="threads that step, mask and encode the games")
    ap.add_argument("--public-url", default=None, help="the address participants use (behind a proxy)")
    return ap


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    if not 0 <= args.port <= 65535:
        raise SystemExit(f"error: --port={args.port} must be in 0..65535")
    if args.workers < 1:
        raise SystemExit(f"error: --workers={args.workers} must be >= 1")
    # Imported here: `--help` and argument errors should not wait for LeRobot to load.
    import uvicorn

    from .server import StudyServer, bind, uvicorn_config
    from .study import load_study

    # Everything that can be refused is refused before the study folder is touched: the study, then the socket.
    try:
        study = load_study(args.study)
        server = StudyServer(study, args.out, workers=args.workers)
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    try:
        sock = bind(args.host, args.port)
    except (OSError, OverflowError) as err:
        raise SystemExit(f"error: cannot listen on --host={args.host} --port={args.port} "
                         f"({getattr(err, 'strerror', None) or err})") from None
    try:
        server.open()
    except (DatasetBusyError, ValueError, OSError) as err:
        sock.close()
        raise SystemExit(f"error: {err}") from None
    try:  # after open(): the cap on connections counts the descriptors the datasets hold
        config = uvicorn_config(server.app(), server.limits)
    except ValueError as err:
        server.close()
        sock.close()
        raise SystemExit(f"error: {err}") from None
    try:
        port = sock.getsockname()[1]
        shown = f"[{args.host}]" if ":" in args.host else args.host
        base = (args.public_url or f"http://{shown}:{port}").rstrip("/")
        if not _is_loopback(args.host):
            logging.warning("listening on %s: other machines can reach this plain-HTTP server; serve it through a "
                            "TLS proxy", args.host)
        atomic_write_json(args.out / "serve.json", {"url": base, "pid": os.getpid(), "port": port})
        people = server.participants
        shared = f"{base}/join/{people.join_token}" if study.recruitment_link else "off (personal invitations only)"
        print(f"lerobot-blindfold-serve: study {study.name!r}, {len(people.all)} of {study.participants} "
              f"participants joined\n  recruitment link: {shared}\n"
              f"  organiser:        {base}/organiser?token={people.organiser_token} (personal invitations too)",
              flush=True)
        # uvicorn handles SIGINT/SIGTERM itself (a graceful close of every connection), then raises the signal
        # again under the handler that was there before: ours, which ends the run here so the datasets get
        # the journal below (the default SIGTERM action would end the process on the spot).
        signal.signal(signal.SIGTERM, _stop)
        _dump_on_sigusr1(server)
        try:
            uvicorn.Server(config).run(sockets=[sock])
        except (_Stopped, KeyboardInterrupt):
            pass
    finally:
        server.close()
        summary = {k: server.datasets.summary(k)["in_dataset"] for k in server.datasets.roots}
        print(f"lerobot-blindfold-serve: stopped; episodes per dataset: {json.dumps(summary)}", file=sys.stderr)


def _dump_on_sigusr1(server: object) -> None:
    """``kill -USR1 <pid>`` writes every thread's stack, every asyncio task's and each session's state to stderr
    (what a hung server waits for), and the server goes on."""
    import asyncio
    import faulthandler

    def dump(signum: int, frame: object) -> None:
        faulthandler.dump_traceback(all_threads=True)
        try:
            for task in asyncio.all_tasks(asyncio.get_running_loop()):
                print(f"task {task.get_name()}:", file=sys.stderr)
                task.print_stack(limit=12, file=sys.stderr)
        except RuntimeError:
            pass
        for index, s in sorted(server.sessions.items()):
            print(f"session {index}: state={server.game.state(s)} current={s.current} seq={s.seq} "
                  f"connected={s.ws is not None} locked={s.lock.locked()} done={sorted(s.done)}", file=sys.stderr)
        sys.stderr.flush()

    signal.signal(signal.SIGUSR1, dump)


class _Stopped(Exception):
    """SIGTERM: stop serving, then write the datasets."""


def _stop(signum: int, frame: object) -> None:
    raise _Stopped


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


if __name__ == "__main__":
    main()
