"""copad-launch with the real nodes: starts both, forwards SIGTERM, reaps, survives nothing."""
import os
import signal
import time

import psutil
import pytest

from copad_testing import pid_exists, wait_until

pytestmark = pytest.mark.integration


def children_of(pid):
    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def launch(ros_isolation, *args, name='launch'):
    return ros_isolation.processes.start(name, ['copad-launch', '--color', 'never',
                                                '-p', 'checkpoint:=none', *args])


def test_launcher_starts_both_nodes_and_sigterm_reaps_everything(ros_isolation, ros_client):
    proc = launch(ros_isolation)
    ros_client.wait_for_publishers('/v2x/fused/tracks', timeout=30)
    ros_client.wait_for_publishers('/v2x/predictions', timeout=30)
    # A publisher is up before the node's first log line; SIGTERM only once both have spoken,
    # so the check that both outputs were forwarded does not race the fusion node's start-up line.
    assert wait_until(lambda: '[fusion]' in proc.output() and '[predictor]' in proc.output(),
                      30), proc.output()
    kids = children_of(proc.pid)
    assert len(kids) >= 2, proc.output()
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.popen.wait(30) == 0, proc.output()
    assert wait_until(lambda: not any(pid_exists(p) for p in kids), 10)
    out = proc.output()
    assert '[fusion]' in out and '[predictor]' in out


def test_kill_9_of_the_launcher_leaves_no_node(ros_isolation, ros_client):
    proc = launch(ros_isolation)
    ros_client.wait_for_publishers('/v2x/predictions', timeout=30)
    kids = children_of(proc.pid)
    assert kids
    os.kill(proc.pid, signal.SIGKILL)
    proc.popen.wait(10)
    assert wait_until(lambda: not any(pid_exists(p) for p in kids), 15), kids


def test_crashed_node_is_restarted_with_backoff_and_counted(ros_isolation, ros_client):
    from diagnostic_msgs.msg import DiagnosticArray
    diag = ros_client.collect('/diagnostics', DiagnosticArray)
    proc = launch(ros_isolation, '--restart', '--backoff', '0.2', '--skip', 'fusion')
    ros_client.wait_for_publishers('/v2x/predictions', timeout=30)
    victim = children_of(proc.pid)[0]
    os.kill(victim, signal.SIGKILL)

    def restarted(m):
        return any(s.name == 'copad_launch: predictor' and
                   any(kv.key == 'restarts' and kv.value == '1' for kv in s.values)
                   for s in m.status)
    diag.wait_for(1, timeout=20, predicate=restarted, what='restart counted in /diagnostics')
    assert wait_until(lambda: any(p != victim for p in children_of(proc.pid)), 20)
    assert 'restarting predictor' in proc.output()
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.popen.wait(30) == 0


def test_node_that_dies_without_restart_gives_a_non_zero_exit(ros_isolation, ros_client):
    proc = launch(ros_isolation, '--skip', 'fusion')
    ros_client.wait_for_publishers('/v2x/predictions', timeout=30)
    os.kill(children_of(proc.pid)[0], signal.SIGKILL)
    assert proc.popen.wait(30) == 1
    assert 'predictor' in proc.output() and 'died' in proc.output()
