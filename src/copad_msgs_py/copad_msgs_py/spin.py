"""``run_node`` / ``spin_resilient``: the nodes' main loop. An exception escaping a callback (or rclpy failing
to deserialise a malformed message on take) is logged, counted and the node keeps spinning;
SIGINT/SIGTERM end the loop cleanly."""
from __future__ import annotations

import gc
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor


def spin_resilient(node, on_error=None) -> None:
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context):
            try:
                executor.spin_once(timeout_sec=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                break
            except Exception as exc:  # noqa: BLE001 - one bad message must not end the node
                node.get_logger().error(f'callback failed, node keeps running: '
                                        f'{type(exc).__name__}: {exc}', throttle_duration_sec=1.0)
                if on_error is not None:
                    on_error(exc)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)


def freeze_startup_objects() -> None:
    """Move everything built so far (modules, torch and the model, rclpy, the node) out of the
    cyclic garbage collector's reach: it lives as long as the process, yet every full
    collection scanned it. Measured in the predictor (~250k objects): a full collection took
    ~150 ms, stopping the inference thread and the executor alike (frames skipped, p99 up);
    after ``gc.freeze()`` 0.0 ms. Objects made later (per frame) are collected as before."""
    gc.collect()
    gc.freeze()


def help_requested(args=None) -> bool:
    """``-h`` / ``--help`` among the arguments before ``--ros-args`` (after it, rclpy's own)."""
    argv = list(sys.argv[1:] if args is None else args)
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    return '-h' in argv or '--help' in argv


def node_help(node_factory) -> str:
    """What ``--help`` prints: the node's ``help_text()`` (topics, parameters with defaults and
    ranges) if it has one, else its module's docstring."""
    if hasattr(node_factory, 'help_text'):
        return node_factory.help_text()
    module = sys.modules.get(getattr(node_factory, '__module__', ''), None)
    return (getattr(module, '__doc__', None) or getattr(node_factory, '__doc__', '') or '').strip()


def help_page(command: str, params_file: str, doc: str, rows) -> str:
    """A node's ``--help``: usage line, its module docstring, then aligned
    'name  default  description' lines of (name, default, description) rows."""
    rows = [(n, repr(d), t) for n, d, t in rows]
    w0 = max(len(r[0]) for r in rows)
    w1 = min(max(len(r[1]) for r in rows), 24)
    table = '\n'.join(f'  {n:<{w0}}  {d:<{w1}}  {t}' for n, d, t in rows)
    return (f'usage: {command} [-h] [--ros-args -p NAME:=VALUE ... --params-file {params_file}]'
            f'\n\n{doc.strip()}\n\nparameters:\n{table}\n\n{QOS_HELP}')


#: The QoS overrides every topic of the suite takes (copad_msgs_py.qos), for --help.
QOS_HELP = ('QoS of every topic: qos_overrides.<resolved topic>.<subscription|publisher>.'
            '<history|depth|reliability|durability>\n  e.g. -p qos_overrides./v2x/vehicle/tracks.'
            'subscription.reliability:=best_effort (README "Connecting a stack with other QoS")')


def run_node(node_factory, args=None) -> None:
    """``main()`` of a CoPAD node: init, build, spin resiliently, shut down cleanly on
    SIGINT/SIGTERM (the node's optional ``close()`` is called before it is destroyed).
    ``-h`` / ``--help`` (before ``--ros-args``) prints :func:`node_help` and starts nothing.

    A :class:`~copad_msgs_py.errors.StartupError` raised while the node is built (a parameter
    out of range...) is printed as one line on stderr and the process exits with status 2."""
    from copad_msgs_py.errors import StartupError
    from copad_msgs_py.params import warn_unknown_parameters
    if help_requested(args):
        print(node_help(node_factory))
        return
    rclpy.init(args=args)
    node = None
    failed = None
    try:
        node = node_factory()
        warn_unknown_parameters(node)
        freeze_startup_objects()
        spin_resilient(node, getattr(node, 'count_callback_error', None))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        failed = exc
    finally:
        if node is not None:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    if failed is not None:
        name = getattr(node_factory, 'NODE_NAME', getattr(node_factory, '__name__', 'node'))
        print(f'[{name}] cannot start: {failed}', file=sys.stderr, flush=True)
        raise SystemExit(2)
