"""copad_testing: integration-test a stack against the CoPAD nodes (a pytest plugin).

Installing the package registers the plugin (entry point ``pytest11``); its fixtures are then
available in every test:

- ``ros_isolation``: unique ``ROS_DOMAIN_ID`` (leased machine-wide), localhost discovery, ROS
  logs under the test's tmp path, and ``.processes`` that ends every started process by its id;
- ``ros_client``: an rclpy node on that domain (``collect``, ``publisher``, ``wait_for_*``).

Helpers: :func:`start_fusion`, :func:`start_predictor`, :func:`play_bag`, :func:`sample_bag`,
:func:`make_tracks`, :func:`straight_line_frames`, :func:`publish_frames`; assertions
:func:`assert_every_agent_predicted`, :func:`assert_probabilities_sum_to_one`,
:func:`assert_latency_within`; metrics :func:`prediction_metrics`; the newest /diagnostics values
of a status :func:`latest_status_values`; a script imported by path :func:`load_module`. See the README section
"Testing your stack against CoPAD".
"""
from copad_testing.isolation import (DomainLease, ManagedProcess, ProcessGroup,  # noqa: F401
                                     isolated_env, pid_exists, wait_until)
from copad_testing.modules import load_module  # noqa: F401


def __getattr__(name):
    # The ROS-dependent helpers import rclpy; load them on first use so that the plugin (and the
    # ROS-free isolation helpers) import cheaply.
    import importlib
    for sub in ('nodes', 'frames', 'assertions', 'ros'):
        mod = importlib.import_module(f'copad_testing.{sub}')
        if not name.startswith('_') and hasattr(mod, name):
            return getattr(mod, name)
    raise AttributeError(f'module copad_testing has no attribute {name!r}')
