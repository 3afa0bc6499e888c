"""A stop request that SIGINT / SIGTERM may set: the one stop flag of the launcher and the bag
tools (ROS-free).

Why not ``threading.Event``: a Python signal handler runs in the main thread *between bytecodes*,
which may be inside ``Event.wait()`` while that thread holds the Event's internal (non-reentrant)
lock. ``Event.set()`` in the handler then waits for a lock its own thread holds, for ever. This
was seen once as ``copad-launch`` ignoring a SIGTERM in CI (its children kept running).

Here the handler takes no lock: it sets a plain attribute and writes one byte to a self-pipe, and
:meth:`StopRequest.wait` is a ``poll()`` on that pipe (poll, not select: a node's process holds
many sockets, and select() cannot watch a descriptor numbered 1024 or more). A signal during the
``poll()`` interrupts it, the handler writes the byte, and the retried ``poll()`` (PEP 475)
returns at once. ``set()`` from another thread wakes a waiter the same way.
"""
from __future__ import annotations

import math
import os
import select
import signal
import threading
import time

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """``set()`` / ``is_set()`` / ``wait(timeout)`` like an Event, safe to set from a signal
    handler. :meth:`install` makes SIGINT and SIGTERM set it (main thread only; elsewhere it is a
    no-op, as Python allows signal handlers only there); :meth:`restore` puts the old handlers
    back. ``signal`` is the number of the signal that set it, or None."""

    def __init__(self):
        self._flag = False
        self.signal: int | None = None
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._read_fd, False)
        os.set_blocking(self._write_fd, False)
        self._poller = select.poll()
        self._poller.register(self._read_fd, select.POLLIN)
        self._old: dict[int, object] = {}

    # -- the flag ----------------------------------------------------------------------
    def set(self) -> None:
        self._flag = True
        try:
            os.write(self._write_fd, b'\0')
        except (BlockingIOError, OSError):      # pipe full (already woken) or closed
            pass

    def is_set(self) -> bool:
        return self._flag

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep until set or ``timeout`` seconds passed; returns :meth:`is_set`."""
        if self._flag:
            return True
        if self._read_fd < 0:                   # closed: nothing can wake it, sleep it out
            time.sleep(timeout or 0.0)
            return self._flag
        ms = None if timeout is None else max(0, math.ceil(timeout * 1000))
        try:
            self._poller.poll(ms)
        except (OSError, ValueError):           # closed under us: behave like a timeout
            pass
        return self._flag

    # -- signals -----------------------------------------------------------------------
    def _handler(self, signum, _frame) -> None:
        self.signal = signum
        self.set()

    def install(self, signals=STOP_SIGNALS) -> 'StopRequest':
        if threading.current_thread() is threading.main_thread():
            for sig in signals:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def close(self) -> None:
        for fd in (self._read_fd, self._write_fd):
            try:
                os.close(fd)
            except OSError:
                pass
        self._read_fd = self._write_fd = -1

    def __del__(self):
        if getattr(self, '_read_fd', -1) >= 0:
            self.close()
