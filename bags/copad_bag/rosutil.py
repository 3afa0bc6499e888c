"""Small rclpy helpers shared by the player and the recorder: a node in its own context, and a
stop flag set by SIGINT / SIGTERM (handled by us, so the bag is always finished cleanly)."""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


class StopFlag:
    """A threading.Event set by SIGINT/SIGTERM while installed (main thread only)."""

    def __init__(self):
        self.event = threading.Event()
        self.signal: int | None = None
        self._old = {}

    def _handler(self, signum, _frame):
        self.signal = signum
        self.event.set()

    def install(self) -> 'StopFlag':
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def is_set(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()

    def wait(self, timeout: float) -> bool:
        return self.event.wait(timeout)


@contextmanager
def ros_node(name: str, ros_args: list[str] | None = None):
    """(context, node) in a fresh rclpy context without rclpy's own signal handlers.
    ``ros_args``: e.g. ``['--ros-args', '-p', 'use_sim_time:=true']``."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    context = rclpy.Context()
    rclpy.init(args=['copad-bag', *(ros_args or [])], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node(name, context=context)
        yield context, node
    finally:
        try:
            if node is not None:
                node.destroy_node()
        finally:
            if context.ok():
                rclpy.shutdown(context=context)
