"""Isolation of ROS 2 test runs on one machine, and processes that cannot outlive their test.

- :class:`DomainLease` picks a ``ROS_DOMAIN_ID`` no other live run on this machine holds (an
  ``flock`` on ``/tmp/copad-ros-domain-<id>.lock``, released when the lease closes or its process
  dies), so two pytest runs in parallel never hear each other.
- :func:`isolated_env` is the environment of one isolated run: that domain,
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (traffic stays on the machine) and ``ROS_LOG_DIR``
  under the run's own directory.
- :class:`ProcessGroup` starts children in their own process group, with a parent-death signal,
  their output in log files, and ends every one of them by its id (SIGTERM, then SIGKILL).
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from copad_launch.supervisor import resolve_executable, set_parent_death_signal

#: Domain ids used for leases. 0 (the default domain of a user's live system) is never used.
DOMAIN_RANGE = range(1, 101)


class DomainLease:
    """An exclusive ROS_DOMAIN_ID on this machine for as long as the lease is open."""

    def __init__(self, lock_dir: str | os.PathLike = '/tmp', start: int | None = None):
        self.lock_dir = Path(lock_dir)
        self.domain_id: int | None = None
        self._fd: int | None = None
        first = start if start is not None else (os.getpid() % len(DOMAIN_RANGE))
        ids = list(DOMAIN_RANGE)
        for k in range(len(ids)):
            candidate = ids[(first + k) % len(ids)]
            fd = os.open(self.lock_dir / f'copad-ros-domain-{candidate}.lock',
                         os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self.domain_id, self._fd = candidate, fd
            return
        raise RuntimeError(f'no free ROS_DOMAIN_ID in {DOMAIN_RANGE} (all leased on this machine)')

    def close(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> 'DomainLease':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def isolated_env(domain_id: int, log_dir: str | os.PathLike, base: dict | None = None) -> dict:
    """Environment for processes of one isolated run (a copy; ``base`` defaults to os.environ)."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)  # deprecated; would print a warning in every child
    env['ROS_LOG_DIR'] = str(log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    Path(log_dir).mkdir(parents=True, exist_ok=True)
    return env


@dataclass
class ManagedProcess:
    """A child started by :class:`ProcessGroup`."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    argv: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        """Everything the process wrote so far (stdout and stderr)."""
        try:
            return self.log_path.read_text(errors='replace')
        except FileNotFoundError:
            return ''


class ProcessGroup:
    """Children of one test (or one launcher): started together, ended together by their ids."""

    def __init__(self, log_dir: str | os.PathLike, env: dict | None = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = env
        self.processes: list[ManagedProcess] = []

    def start(self, name: str, argv: list[str], *, env: dict | None = None,
              cwd: str | None = None) -> ManagedProcess:
        """Start ``argv`` in a new process group; its output goes to ``<log_dir>/<name>.log``."""
        argv = [resolve_executable(argv[0]), *argv[1:]]
        log_path = self.log_dir / f'{name}.log'
        log = open(log_path, 'ab')
        child_env = dict(env if env is not None else (self.env or os.environ))
        popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 env=child_env, cwd=cwd, start_new_session=True,
                                 preexec_fn=set_parent_death_signal)
        log.close()
        proc = ManagedProcess(name=name, popen=popen, log_path=log_path, argv=list(argv))
        self.processes.append(proc)
        return proc

    def python(self, name: str, module_or_args: list[str], **kwargs) -> ManagedProcess:
        """Start ``sys.executable`` with the given arguments (e.g. ``['-m', 'copad_fusion.node']``)."""
        return self.start(name, [sys.executable, *module_or_args], **kwargs)

    @staticmethod
    def stop(proc: ManagedProcess, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int | None:
        """Send ``sig`` to the process group, wait, then SIGKILL what is left. Returns the exit code."""
        if proc.alive():
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                proc.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                pass
        # Whatever is left of its group (grandchildren included) goes too.
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            return proc.popen.wait(timeout=5)
        except subprocess.TimeoutExpired:
            return None

    def stop_all(self, timeout: float = 10.0) -> dict[str, int | None]:
        """End every child by its id (in reverse start order); returns {name: exit code}."""
        codes = {}
        for proc in reversed(self.processes):
            codes[proc.name] = self.stop(proc, timeout=timeout)
        return codes

    def __enter__(self) -> 'ProcessGroup':
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()


def pid_exists(pid: int) -> bool:
    """True if a process (not a zombie) with this id exists."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            state = f.read().rsplit(')', 1)[1].split()[0]
        return state != 'Z'
    except (FileNotFoundError, IndexError):
        return False


def wait_until(predicate, timeout: float, interval: float = 0.05) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` seconds passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())
