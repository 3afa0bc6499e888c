"""Foundation: the environment, the interfaces across processes, and a real colcon workspace."""
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from copad_testing import pid_exists

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / '.venv'

TALKER = textwrap.dedent('''
    import signal, sys, time
    import numpy as np
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from copad_msgs.msg import TrackArray
    from copad_msgs_py.arrays import TrackArrays
    from copad_msgs_py.convert import arrays_to_track_array
    rclpy.init()
    node = rclpy.create_node('talker')
    pub = node.create_publisher(TrackArray, '/test/tracks', 10)
    a = TrackArrays.empty(3, stamp_ns=1_700_000_000_100_000_000)
    a.id[:] = [7, 8, 9]
    a.position[:, 0] = [419849.37, 419850.0, 419851.25]
    msg = arrays_to_track_array(a)
    try:
        while rclpy.ok():
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
''')


@pytest.mark.integration
def test_track_array_crosses_processes_in_an_isolated_domain(ros_isolation, ros_client):
    from copad_msgs.msg import TrackArray
    from copad_msgs_py.convert import track_array_to_arrays
    env = ros_isolation.env
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert os.environ['ROS_DOMAIN_ID'] == env['ROS_DOMAIN_ID'] != '0'
    collector = ros_client.collect('/test/tracks', TrackArray)
    talker = ros_isolation.processes.python('talker', ['-c', TALKER])
    msgs = collector.wait_for(1, timeout=20)
    a = track_array_to_arrays(msgs[0])
    assert a.id.tolist() == [7, 8, 9]
    np.testing.assert_array_equal(a.position[:, 0], [419849.37, 419850.0, 419851.25])
    assert a.stamp_ns == 1_700_000_000_100_000_000
    code = ros_isolation.processes.stop(talker)
    assert code is not None and not pid_exists(talker.pid), talker.output()


@pytest.mark.integration
def test_other_domain_hears_nothing(ros_isolation):
    """A node on another domain id does not receive the isolated run's traffic."""
    from copad_msgs.msg import TrackArray
    from copad_testing.isolation import DomainLease
    from copad_testing.ros import CollectTimeout, RosTestNode
    with DomainLease(start=50) as other:
        assert other.domain_id != ros_isolation.domain_id
        with RosTestNode(other.domain_id, 'eavesdropper') as eaves, \
                RosTestNode(ros_isolation.domain_id, 'listener') as listener:
            c_other = eaves.collect('/test/tracks', TrackArray)
            c_same = listener.collect('/test/tracks', TrackArray)
            ros_isolation.processes.python('talker', ['-c', TALKER])
            c_same.wait_for(1, timeout=20)
            with pytest.raises(CollectTimeout, match=r'/test/tracks.*got 0 matching'):
                c_other.wait_for(1, timeout=1.0)


def test_setup_is_skipped_when_nothing_changed():
    t0 = time.monotonic()
    out = subprocess.run(['bash', str(ROOT / 'tools/setup_env.sh')], capture_output=True, text=True,
                         check=True)
    assert 'skipped' in out.stdout, out.stdout + out.stderr
    assert time.monotonic() - t0 < 30


def test_interfaces_import_in_the_venv_python():
    out = subprocess.run([str(VENV / 'bin/python'), '-c',
                          'from copad_msgs.msg import TrackArray, PredictionArray, LaneMap; print("ok")'],
                         capture_output=True, text=True, env={**os.environ})
    assert out.returncode == 0 and out.stdout.strip() == 'ok', out.stderr


@pytest.mark.slow
def test_colcon_builds_the_packages_as_a_ros2_workspace(tmp_path):
    """src/ and bags/ in a throwaway colcon workspace build, and the installed interfaces import."""
    ws = tmp_path / 'ws'
    shutil.copytree(ROOT / 'src', ws / 'src', ignore=shutil.ignore_patterns(
        '__pycache__', '*.egg-info', 'test', 'fixtures'))
    shutil.copytree(ROOT / 'bags', ws / 'src' / 'bags', ignore=shutil.ignore_patterns(
        '__pycache__', '*.egg-info', 'test', '*.mcap', '*.db3', 'sample*'))
    env = {k: v for k, v in os.environ.items()
           if k not in ('LD_LIBRARY_PATH', '_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'PYTHONPATH')}
    # What sourcing a ROS 2 installation does: put it on the ament and cmake prefix paths.
    env.update(AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV),
               ROS_LOG_DIR=str(tmp_path / 'log'))
    build = subprocess.run(
        [str(VENV / 'bin/colcon'), '--log-base', str(ws / 'log'), 'build', '--base-paths', 'src',
         '--cmake-args', f'-DPython3_EXECUTABLE={VENV / "bin/python"}', '-DBUILD_TESTING=OFF'],
        cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-4000:] + build.stderr[-4000:]
    install = ws / 'install'
    expected = {'copad_msgs', 'copad_dataset', 'copad_sim', 'copad_fusion', 'copad_predictor',
                'copad_launch', 'copad_testing', 'copad_bag'}
    assert expected <= {p.name for p in install.iterdir() if p.is_dir()}
    # ros2 run finds executables in lib/<package>/.
    assert (install / 'copad_fusion/lib/copad_fusion/copad-fusion-node').exists()
    assert (install / 'copad_predictor/lib/copad_predictor/copad-predictor-node').exists()
    # The workspace's own copad_msgs (not the venv's) imports once its prefix is on the paths.
    site = install / 'copad_msgs/lib/python3.11/site-packages'
    probe = subprocess.run(
        [sys.executable, '-c', 'import copad_msgs.msg, copad_msgs_py; '
         'print(copad_msgs.msg.__file__, copad_msgs_py.__file__)'],
        env={**env, 'PYTHONPATH': str(site), 'PYTHONNOUSERSITE': '1',
             'LD_LIBRARY_PATH': f'{install / "copad_msgs/lib"}:{VENV / "lib"}'},
        capture_output=True, text=True, cwd=tmp_path)
    assert probe.returncode == 0, probe.stderr
    assert str(install) in probe.stdout.split()[0]
