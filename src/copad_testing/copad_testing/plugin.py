"""pytest plugin (registered through the ``pytest11`` entry point of copad_testing).

Fixtures:
- ``ros_isolation``: a :class:`RosIsolation` (unique ROS_DOMAIN_ID leased on this machine,
  localhost discovery, log dir under the test's tmp path, a :class:`ProcessGroup` whose every
  process is ended by its id when the test ends).
- ``ros_client``: a :class:`~copad_testing.ros.RosTestNode` on that domain, shut down after the test.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from copad_testing.isolation import DomainLease, ProcessGroup, isolated_env


@dataclass
class RosIsolation:
    domain_id: int
    env: dict
    log_dir: Path
    processes: ProcessGroup


@pytest.fixture
def ros_isolation(tmp_path, monkeypatch):
    """An isolated ROS 2 run for one test; every process started through it ends with the test."""
    lease = DomainLease()
    log_dir = tmp_path / 'ros_log'
    env = isolated_env(lease.domain_id, log_dir)
    # The test process itself (rclpy in the test) uses the same settings.
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR'):
        monkeypatch.setenv(key, env[key])
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    group = ProcessGroup(tmp_path / 'proc_logs', env=env)
    try:
        yield RosIsolation(lease.domain_id, env, log_dir, group)
    finally:
        group.stop_all()
        lease.close()


@pytest.fixture
def ros_client(ros_isolation):
    """An rclpy test node on the isolated domain (collect / publish helpers)."""
    from copad_testing.ros import RosTestNode
    node = RosTestNode(ros_isolation.domain_id)
    try:
        yield node
    finally:
        node.close()
