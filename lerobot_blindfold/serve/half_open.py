"""Half-open connections, as a stranger holds them against a server: each starts a request and never finishes
its headers (a slowloris). Used by ``benchmarks/serve_load.py --half-open`` and the tests of ``connections.py``.

Each connection comes from one of ``sources`` (any 127.x.y.z is this machine's loopback, so one machine plays
many addresses), sends a request line and one header, then waits. A connection the server closes is counted as
refused (it answered 503 first) or timed out (closed without a word), and opened again ``reopen_s`` later (None:
never), so the stranger keeps trying to hold ``n``. Runs in a thread of its own, blocking nobody's event loop.
"""

from __future__ import annotations

import selectors
import socket
import threading
import time
from dataclasses import dataclass

START = b"GET / HTTP/1.1\r\nHost: x\r\n"  # never followed by the blank line that ends the headers


@dataclass
class HalfOpenStats:
    opened: int = 0
    refused: int = 0
    """Closed by the server after a 503 (a cap on connections)."""
    timed_out: int = 0
    """Closed by the server without an answer (the deadline for the headers)."""
    failed: int = 0
    """Connections that could not be opened at all (a full accept queue, a server restarting)."""
    held: int = 0
    """Open now, as this side sees it (the kernel completes a connection the server has yet to accept)."""
    max_held: int = 0


class HalfOpenConnections:
    """``n`` half-open connections to ``host:port`` from ``sources`` (round robin), in a background thread:
    ``with HalfOpenConnections(...) as attack: ...``; ``attack.stats`` counts what the server did with them."""

    def __init__(self, host: str, port: int, n: int, sources: tuple[str, ...] = ("127.0.0.1",),
                 reopen_s: float | None = 1.0) -> None:
        self.host, self.port, self.n, self.sources, self.reopen_s = host, port, n, sources, reopen_s
        self.stats = HalfOpenStats()
        self.answers: list[bytes] = []  # the first bytes of each answer the server sent before closing
        self._sel = selectors.DefaultSelector()
        self._due: list[tuple[float, str]] = []  # (when, source) of connections to open
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="half-open", daemon=True)

    def __enter__(self) -> HalfOpenConnections:
        now = time.monotonic()
        self._due = [(now, self.sources[i % len(self.sources)]) for i in range(self.n)]
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> HalfOpenStats:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(30)
        for key in list(self._sel.get_map().values()):
            key.fileobj.close()
        self._sel.close()
        self.stats.held = 0
        return self.stats

    def wait_settled(self, timeout_s: float) -> bool:
        """Wait until every connection was opened and the server closed each of them (``reopen_s=None``)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                s = self.stats
                if not self._due and s.held == 0 and s.opened + s.failed >= self.n:
                    return True
            time.sleep(0.05)
        return False

    def _open(self, source: str) -> None:
        sock = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_STREAM)
        try:
            sock.bind((source, 0))
            sock.settimeout(5.0)
            sock.connect((self.host, self.port))
            sock.sendall(START)
            sock.setblocking(False)
        except OSError:
            sock.close()
            self.stats.failed += 1
            self._again(source)
            return
        self._sel.register(sock, selectors.EVENT_READ, [source, b""])
        self.stats.opened += 1
        self.stats.held += 1
        self.stats.max_held = max(self.stats.max_held, self.stats.held)

    def _again(self, source: str) -> None:
        if self.reopen_s is not None and not self._stop.is_set():
            self._due.append((time.monotonic() + self.reopen_s, source))

    def _readable(self, key: selectors.SelectorKey) -> None:
        source, got = key.data
        try:
            data = key.fileobj.recv(4096)
        except BlockingIOError:
            return
        except OSError:  # reset by the server
            data = b""
        if data:
            key.data[1] = (got + data)[:64]
            return
        self._sel.unregister(key.fileobj)
        key.fileobj.close()
        with self._lock:
            self.stats.held -= 1
            if got.startswith(b"HTTP/1.1 503"):
                self.stats.refused += 1
            else:
                self.stats.timed_out += 1
            self.answers.append(got)
        self._again(source)

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            due = [d for d in self._due if d[0] <= now]
            if due:
                self._due = [d for d in self._due if d[0] > now]
                for _, source in due:
                    with self._lock:
                        self._open(source)
            if self._sel.get_map():
                for key, _ in self._sel.select(timeout=0.05):
                    self._readable(key)
            else:
                time.sleep(0.05)
