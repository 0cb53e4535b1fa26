"""How many connections the server holds, and for how long: no client can starve it by opening connections and
never finishing a request.

uvicorn's own settings do their part (``uvicorn_settings``): ``timeout_keep_alive`` closes a connection idle
after a response, ``h11_max_incomplete_event_size`` bounds a request's line and headers, ``limit_concurrency``
answers 503 once the server holds its total of connections, ``backlog`` bounds the kernel's queue of connections
not yet accepted (and how many asyncio accepts in one go); the websocket pings (``ws_ping_interval`` /
``ws_ping_timeout``, ``server.uvicorn_config``) close a participant's connection whose other end is gone. What
uvicorn lacks is a deadline for a request's headers (its issue #157, "--timeout-request-start") and a refusal
before a connection holds a descriptor: a client that opens connections and never finishes a request (or sends
a byte now and then, which resets the keep-alive timer) holds them for ever, and 400 of them under a
256-descriptor limit left no descriptor for a participant's journal. ``GuardedH11Protocol`` is uvicorn's h11
protocol with the two added, handed to uvicorn as its ``http`` protocol class:

- a request's line and headers must be complete within ``header_timeout_s`` of the connection's start (or of
  the previous response's end); otherwise the connection is closed;
- a connection past ``max_connections`` in all, or past ``max_per_address`` plain-HTTP connections of its
  address, is answered 503 and closed as it is accepted. Connections from the reverse proxy uvicorn trusts
  (``forwarded_allow_ips``: 127.0.0.1 and ::1 unless set) count in the total only: behind a proxy every
  participant comes from its address, and the proxy limits per client (nginx: ``limit_conn``). A websocket
  (a participant who joined: one per token, a second tab replaces the first) counts in the total only.

The total is kept under the process's descriptor limit (``RLIMIT_NOFILE``) less what the server has open at
start, the connections being refused (``ACCEPT_BATCHES_IN_FLIGHT`` accept batches) and a margin for the datasets'
files, so the journal always finds a descriptor.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

log = logging.getLogger("lerobot_blindfold.serve")
FILES_MARGIN = 64  # descriptors kept for the datasets (journal, parquet, metadata) above what is open at start
# asyncio accepts up to ``backlog`` connections per pass of its loop and a refused one holds its descriptor for three
# passes (the accept task, connection_made, connection_lost): under a flood three batches are open at once; one spare
ACCEPT_BATCHES_IN_FLIGHT = 4
REFUSED = (b"HTTP/1.1 503 Service Unavailable\r\ncontent-type: text/plain; charset=utf-8\r\nconnection: close\r\n"
           b"retry-after: 5\r\ncontent-length: 24\r\n\r\ntoo many connections now")


@dataclass(frozen=True)
class ConnectionLimits:
    """What one client may hold of the server."""

    header_timeout_s: float = 10.0
    """Seconds for a request's line and headers, from the connection's start or the previous response's end."""
    idle_timeout_s: int = 5
    """Seconds a connection may sit idle after a response (uvicorn's ``timeout_keep_alive``)."""
    max_connections: int | None = None
    """Open connections in all (HTTP and websockets); None: 1024, or less where the descriptor limit says so."""
    max_per_address: int = 32
    """Open plain-HTTP connections per client address (a trusted proxy's excepted); 0: no per-address cap."""
    max_header_bytes: int = 8192
    """A request's line and headers (uvicorn's ``h11_max_incomplete_event_size``); ours need well under 2 KiB."""
    backlog: int = 32
    """Connections the kernel queues before they are accepted; also how many asyncio accepts in one go (the
    descriptors kept for connections being refused are ``ACCEPT_BATCHES_IN_FLIGHT`` times this)."""

    def __post_init__(self) -> None:
        if not self.header_timeout_s > 0 or not self.idle_timeout_s > 0:
            raise ValueError(f"header_timeout_s={self.header_timeout_s} and idle_timeout_s={self.idle_timeout_s} "
                             "must be > 0")
        if self.max_connections is not None and self.max_connections < 1:
            raise ValueError(f"max_connections={self.max_connections} must be >= 1 (or None: from the limit)")
        if self.max_per_address < 0 or self.backlog < 1 or self.max_header_bytes < 1024:
            raise ValueError(f"max_per_address={self.max_per_address} must be >= 0, backlog={self.backlog} >= 1, "
                             f"max_header_bytes={self.max_header_bytes} >= 1024")

    def total(self) -> int:
        """``max_connections``, or what the descriptor limit leaves: the limit less the descriptors open now,
        ``ACCEPT_BATCHES_IN_FLIGHT`` accept batches (connections accepted before the cap sees them, and refused
        ones still closing) and ``FILES_MARGIN``."""
        if self.max_connections is not None:
            return self.max_connections
        limit, open_now = _descriptor_limit(), _open_descriptors()
        left = limit - open_now - ACCEPT_BATCHES_IN_FLIGHT * self.backlog - FILES_MARGIN
        if left < 8:
            raise ValueError(f"the descriptor limit (ulimit -n {limit}) leaves {left} connections to the server "
                             f"({open_now} descriptors open); raise it (ulimit -n 1024) or pass "
                             "ConnectionLimits(max_connections=)")
        total = min(1024, left)
        log.info("at most %d connections at once (ulimit -n %d, %d descriptors open now)", total, limit, open_now)
        return total


def _descriptor_limit() -> int:
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
        return soft if soft != resource.RLIM_INFINITY else 1 << 20
    except (ImportError, OSError, ValueError):  # not a POSIX system: assume a common default
        return 1024


def _open_descriptors() -> int:
    try:
        return len(os.listdir("/proc/self/fd"))
    except OSError:  # no /proc: a generous guess
        return 128


def uvicorn_settings(limits: ConnectionLimits, forwarded_allow_ips: str | None = None) -> dict[str, Any]:
    """The ``uvicorn.Config`` arguments that carry ``limits``: uvicorn's own settings and the guarded protocol."""
    total = limits.total()
    trusted = forwarded_allow_ips if forwarded_allow_ips is not None else os.environ.get("FORWARDED_ALLOW_IPS",
                                                                                         "127.0.0.1,::1")
    return {"http": guarded_protocol(limits, total, _trusted(trusted)), "timeout_keep_alive": limits.idle_timeout_s,
            "h11_max_incomplete_event_size": limits.max_header_bytes, "limit_concurrency": total,
            "backlog": limits.backlog, "forwarded_allow_ips": trusted}


def _trusted(spec: str) -> Any:
    """Whether a peer address is one of uvicorn's trusted proxies (``forwarded_allow_ips``: addresses, networks,
    ``*``), as its ProxyHeadersMiddleware reads the setting."""
    items = [s.strip() for s in spec.split(",") if s.strip()]
    if "*" in items:
        return lambda host: True
    networks, literals = [], set()
    for item in items:
        try:
            networks.append(ipaddress.ip_network(item, strict=False))
        except ValueError:
            literals.add(item)  # a unix socket path or a name, compared as it is

    def trusted(host: str) -> bool:
        if host in literals:
            return True
        try:
            address = ipaddress.ip_address(host)
        except ValueError:
            return False
        return any(address in net for net in networks)

    return trusted


class _Refusals:
    """Refused connections, said at most once every 10 s (an attack must not fill the log)."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self.said = -float("inf")

    def note(self, why: str) -> None:
        self.counts[why] += 1
        now = time.monotonic()
        if now - self.said >= 10.0:
            log.warning("refused connections (since the last such line): %s", dict(self.counts))
            self.counts.clear()
            self.said = now


def guarded_protocol(limits: ConnectionLimits, total: int, trusted: Any) -> type:
    """uvicorn's h11 protocol with a deadline for each request's headers and the caps of ``limits`` (``total``
    in all), sharing one count per address among the connections of one server."""
    import h11
    from uvicorn.protocols.http.h11_impl import H11Protocol

    per_address: Counter[str] = Counter()
    refusals = _Refusals()

    class GuardedH11Protocol(H11Protocol):
        _address: str | None = None  # counted in per_address while this is a plain-HTTP connection
        _deadline: Any = None  # the header timer while a request is awaited
        _awaited_after: Any = None  # the request cycle that ended when the timer started (None: none yet)

        def connection_made(self, transport: Any) -> None:
            super().connection_made(transport)  # counts it in the server's connections, reads the peer
            host = self.client[0] if self.client else None
            if len(self.connections) > total:
                return self._refuse(transport, "over the total")
            if limits.max_per_address and host is not None and not trusted(host):
                if per_address[host] >= limits.max_per_address:
                    return self._refuse(transport, f"over {limits.max_per_address} from one address")
                per_address[host] += 1
                self._address = host
            self._await_request()

        def _refuse(self, transport: Any, why: str) -> None:
            refusals.note(why)
            transport.write(REFUSED)
            transport.close()

        def _await_request(self) -> None:
            self._awaited_after = self.cycle
            self._deadline = self.loop.call_later(limits.header_timeout_s, self._headers_too_late)

        def _stop_waiting(self) -> None:
            if self._deadline is not None:
                self._deadline.cancel()
                self._deadline = None

        def _headers_too_late(self) -> None:
            self._deadline = None
            if not self.transport.is_closing():
                refusals.note(f"headers not complete in {limits.header_timeout_s:g} s")
                self.transport.close()

        def _release(self) -> None:
            self._stop_waiting()
            if self._address is not None:
                per_address[self._address] -= 1
                if per_address[self._address] <= 0:
                    del per_address[self._address]
                self._address = None

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self._deadline is not None and self.cycle is not self._awaited_after:  # a request's headers came
                self._stop_waiting()

        def on_response_complete(self) -> None:
            ended = self.cycle
            super().on_response_complete()  # may parse a pipelined request: then that one is under way
            if not self.transport.is_closing() and self.cycle is ended and self.conn.our_state is not h11.ERROR:
                self._stop_waiting()
                self._await_request()  # the next request (or the rest of this one's body) has a deadline too

        def handle_websocket_upgrade(self, event: Any) -> None:
            self._release()  # a websocket now: counted in the total by uvicorn's websocket protocol
            super().handle_websocket_upgrade(event)

        def connection_lost(self, exc: Exception | None) -> None:
            self._release()
            super().connection_lost(exc)

    return GuardedH11Protocol
