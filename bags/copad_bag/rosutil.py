"""Small rclpy helpers shared by the player and the recorder: a node in its own context without
rclpy's signal handlers. SIGINT / SIGTERM set a :class:`copad_msgs_py.stop.StopRequest` instead
(handled by us, so the bag is always finished cleanly)."""
from __future__ import annotations

from contextlib import contextmanager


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
