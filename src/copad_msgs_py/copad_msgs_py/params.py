"""Parameters given to a node that it does not have (rclpy ignores them without a word).

``copad-predictor-node --ros-args -p num_thread:=2`` would run with the default thread count
and say nothing; :func:`warn_unknown_parameters` (called by :func:`copad_msgs_py.spin.run_node`
once the node is built) logs one warning naming each unknown parameter and the closest known
name, so a typo in a command line or a YAML file is seen at start-up.
"""
from __future__ import annotations

import difflib


def unknown_parameters(node) -> list[tuple[str, str]]:
    """[(given name, closest declared name or '')] of the overrides the node never declared."""
    overrides = getattr(node, '_parameter_overrides', None) or {}
    declared = set(node._parameters) if hasattr(node, '_parameters') else set()
    out = []
    for name in sorted(overrides):
        if name in declared:
            continue
        close = difflib.get_close_matches(name, sorted(declared), n=1, cutoff=0.6)
        out.append((name, close[0] if close else ''))
    return out


def warn_unknown_parameters(node) -> list[tuple[str, str]]:
    unknown = unknown_parameters(node)
    if unknown:
        text = ', '.join(f'{n!r}' + (f' (did you mean {c!r}?)' if c else '') for n, c in unknown)
        node.get_logger().warn(f'ignored unknown parameter(s): {text}; '
                               f'`ros2 param list` / --help shows the known ones')
    return unknown
