"""Supervision of child processes (ROS-free): start, prefix their output, forward signals,
restart with backoff, and reap every one of them.

Guarantees, and how they are kept:
- *No orphan survives the supervisor*: each child runs in its own process group with a Linux
  parent-death signal (``PR_SET_PDEATHSIG``), so even ``kill -9`` of the supervisor ends it; on a
  normal stop the whole group of each child gets SIGINT, then SIGTERM, then SIGKILL.
- *A crash is visible*: a child that exits while it should be running is reported, restarted
  with exponential backoff when enabled (``restart=True``, up to ``max_restarts``), and otherwise
  makes :meth:`Supervisor.run` return non-zero.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from copad_msgs_py.stop import StopRequest

_PR_SET_PDEATHSIG = 1
COLORS = ('\033[36m', '\033[35m', '\033[33m', '\033[32m', '\033[34m', '\033[31m')
RESET = '\033[0m'


def resolve_executable(name: str) -> str:
    """A bare command name -> the console script beside ``sys.executable`` when there is one
    (the venv's ``bin/`` need not be on PATH), else unchanged (left to the PATH lookup)."""
    if os.sep in name:
        return name
    beside = Path(sys.executable).parent / name
    return str(beside) if beside.exists() else name


def _load_prctl():
    try:
        return ctypes.CDLL('libc.so.6', use_errno=True).prctl
    except OSError:                   # not glibc Linux: no parent-death signal
        return None


# Looked up once, here in the parent: the child runs only this function pointer between fork and
# exec (a dlopen there could deadlock on a loader lock another thread held at the fork).
_PRCTL = _load_prctl()


def set_parent_death_signal() -> None:
    """(In a child, between fork and exec.) SIGTERM this process when its parent dies, even by
    SIGKILL (Linux ``prctl(PR_SET_PDEATHSIG)``)."""
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class ChildSpec:
    """What to run. ``oneshot`` children (a bag player) may end on their own with code 0."""

    name: str
    argv: list[str]
    env: dict | None = None
    oneshot: bool = False
    #: When a oneshot child finishes, stop everything (the demo: bag played -> done).
    stop_all_when_done: bool = False
    #: Seconds after the supervisor starts before this child is started (e.g. the bag player
    #: waits for the nodes' discovery).
    start_delay_s: float = 0.0


@dataclass
class ChildState:
    spec: ChildSpec
    popen: subprocess.Popen | None = None
    restarts: int = 0
    exit_codes: list[int] = field(default_factory=list)
    next_start: float = 0.0
    finished: bool = False          # ended and will not be restarted
    failed: bool = False            # ended unexpectedly
    reader: threading.Thread | None = None

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen else None

    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None


class Supervisor:
    """Runs a set of children until a signal, a failure, or a oneshot child finishing."""

    def __init__(self, specs: list[ChildSpec], *, restart: bool = False, max_restarts: int = 5,
                 backoff_s: float = 0.5, backoff_max_s: float = 10.0, color: bool | None = None,
                 stop_timeout_s: float = 10.0, out=None, on_tick=None):
        self.children = [ChildState(s) for s in specs]
        self.restart, self.max_restarts = restart, max_restarts
        self.backoff_s, self.backoff_max_s = backoff_s, backoff_max_s
        self.stop_timeout_s = stop_timeout_s
        self.out = out or sys.stdout
        self.color = self.out.isatty() if color is None else color
        self.on_tick = on_tick
        # Not a threading.Event: SIGINT/SIGTERM set it (see copad_msgs_py.stop for why).
        self._stop = StopRequest()
        self._lock = threading.Lock()
        self.width = max((len(s.name) for s in specs), default=0)

    # -- output ------------------------------------------------------------------------
    def _prefix(self, index: int, name: str) -> str:
        tag = f'[{name}]'.ljust(self.width + 2)
        return f'{COLORS[index % len(COLORS)]}{tag}{RESET} ' if self.color else f'{tag} '

    def say(self, text: str) -> None:
        with self._lock:
            self.out.write(self._prefix(-1, 'launch') + text + '\n')
            self.out.flush()

    def _pump(self, index: int, child: ChildState, stream) -> None:
        prefix = self._prefix(index, child.spec.name)
        for raw in iter(stream.readline, b''):
            with self._lock:
                self.out.write(prefix + raw.decode(errors='replace').rstrip('\n') + '\n')
                self.out.flush()
        stream.close()

    # -- lifecycle ---------------------------------------------------------------------
    def _start(self, index: int, child: ChildState) -> None:
        env = dict(child.spec.env if child.spec.env is not None else os.environ)
        env.setdefault('PYTHONUNBUFFERED', '1')
        child.popen = subprocess.Popen(child.spec.argv, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                       # own process group: signals reach its whole tree
                                       process_group=0,
                                       preexec_fn=set_parent_death_signal)
        child.reader = threading.Thread(target=self._pump, args=(index, child, child.popen.stdout),
                                        daemon=True)
        child.reader.start()
        self.say(f'started {child.spec.name} (pid {child.popen.pid})')

    def request_stop(self) -> None:
        self._stop.set()

    def run(self) -> int:
        """Start all children and supervise them. Returns 0 if nothing failed, else 1."""
        # Signals can only be caught in the main thread (tests drive run() from another one);
        # install() is a no-op elsewhere.
        self._stop.install()
        try:
            t0 = time.monotonic()
            for i, child in enumerate(self.children):
                if child.spec.start_delay_s > 0:
                    child.next_start = t0 + child.spec.start_delay_s
                else:
                    self._start(i, child)
            while not self._stop.is_set():
                if self._tick():
                    break
                if self.on_tick:
                    self.on_tick(self)
                self._stop.wait(0.1)
        finally:
            self.stop_all()
            self._stop.restore()
        return 1 if any(c.failed for c in self.children) else 0

    def _tick(self) -> bool:
        """Check children once; True when the supervisor should stop."""
        now = time.monotonic()
        for i, child in enumerate(self.children):
            if child.finished:
                continue
            if child.popen is None:                       # waiting for a restart
                if now >= child.next_start:
                    self._start(i, child)
                continue
            code = child.popen.poll()
            if code is None:
                continue
            child.exit_codes.append(code)
            if child.reader:
                child.reader.join(timeout=1)
            if child.spec.oneshot and code == 0:
                child.finished = True
                self.say(f'{child.spec.name} finished')
                if child.spec.stop_all_when_done:
                    return True
                continue
            self.say(f'{child.spec.name} (pid {child.popen.pid}) died with exit code {code}')
            if self.restart and child.restarts < self.max_restarts:
                delay = min(self.backoff_s * 2 ** child.restarts, self.backoff_max_s)
                child.restarts += 1
                child.popen = None
                child.next_start = now + delay
                self.say(f'restarting {child.spec.name} in {delay:.1f} s '
                         f'(restart {child.restarts}/{self.max_restarts})')
            else:
                child.finished = child.failed = True
                return True
        return all(c.finished for c in self.children)

    def stop_all(self) -> None:
        """SIGINT every child's group, then SIGTERM, then SIGKILL; reap all."""
        live = [c for c in self.children if c.running()]
        for sig, wait in ((signal.SIGINT, self.stop_timeout_s), (signal.SIGTERM, 3.0),
                          (signal.SIGKILL, 3.0)):
            for c in live:
                try:
                    os.killpg(c.popen.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while live and time.monotonic() < deadline:
                live = [c for c in live if c.popen.poll() is None]
                time.sleep(0.05)
            if not live:
                break
        for c in self.children:
            if c.popen is not None:
                try:
                    os.killpg(c.popen.pid, signal.SIGKILL)   # grandchildren, if any
                except (ProcessLookupError, PermissionError):
                    pass
                try:
                    c.popen.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    pass
                if c.reader:
                    c.reader.join(timeout=1)
