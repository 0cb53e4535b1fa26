"""Stopping work that runs in threads the way Ctrl-C stops the main thread.

Python delivers a signal to the main thread only, but an experiment's jobs (a recording, the wait on a training or
an evaluation) run in its launcher's worker threads. When the driver is told to stop, ``interrupt_threads`` raises
``KeyboardInterrupt`` in every thread inside ``interruptible()``, so each job ends through the same ``except
KeyboardInterrupt`` path a Ctrl-C takes (the recorder puts its finished episodes into the dataset). A thread inside
``held()`` (a batch append, made whole or not at all) gets it as it leaves the block, as the main thread gets a
Ctrl-C held off there.
"""

from __future__ import annotations

import ctypes
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_lock = threading.Lock()
_held: dict[int, int] = {}  # interruptible thread -> how many held() blocks it is inside
_pending: set[int] = set()  # interruptible threads told to stop while inside held()


@contextmanager
def interruptible() -> Iterator[None]:
    """Let ``interrupt_threads`` stop the calling (worker) thread while it runs the block."""
    ident = threading.get_ident()
    with _lock:
        _held[ident] = 0
    try:
        yield
    finally:
        with _lock:  # an interrupt set just before this is raised here, still inside the block's caller
            _held.pop(ident, None)
            _pending.discard(ident)


def interrupt_threads() -> int:
    """Raise KeyboardInterrupt in every thread inside ``interruptible()`` (deferred to the end of its ``held()``
    block, if in one); the number of threads told."""
    with _lock:
        for ident, depth in _held.items():
            if depth:
                _pending.add(ident)
            else:
                _raise_in(ident)
        return len(_held)


@contextmanager
def held() -> Iterator[None]:
    """Hold a stop off for the block, then deliver it: Ctrl-C (SIGINT) in the main thread, ``interrupt_threads``
    in an interruptible thread (elsewhere the block runs as it is)."""
    if threading.current_thread() is threading.main_thread():
        caught: list[int] = []
        previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, previous)
        if caught:
            raise KeyboardInterrupt
        return
    ident = threading.get_ident()
    with _lock:
        tracked = ident in _held
        if tracked:
            _held[ident] += 1
    try:
        yield
    finally:
        if tracked:
            with _lock:
                _held[ident] -= 1
                deliver = _held[ident] == 0 and ident in _pending
                if deliver:
                    _pending.discard(ident)
    if tracked and deliver:
        raise KeyboardInterrupt


def _raise_in(ident: int) -> None:
    # CPython raises it in that thread at its next bytecode: a thread blocked in a system call (waiting on a child
    # process) gets it once the call returns, which the launcher makes happen by stopping the child.
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(ident), ctypes.py_object(KeyboardInterrupt))
