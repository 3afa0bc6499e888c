"""copad_testing itself: isolation of parallel runs, readable failures, the README example."""
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from copad_testing.isolation import DomainLease

ROOT = Path(__file__).resolve().parents[3]

CROSSTALK_TEST = textwrap.dedent('''
    import os, time
    from std_msgs.msg import String

    def test_only_my_own_messages(ros_isolation, ros_client):
        token = os.environ['RUN_TOKEN']
        print('DOMAIN', ros_isolation.domain_id, flush=True)
        got = ros_client.collect('/copad_test/chatter', String)
        pub = ros_client.publisher('/copad_test/chatter', String)
        deadline = time.monotonic() + 6
        while time.monotonic() < deadline:        # both runs publish at the same time
            pub.publish(String(data=token))
            time.sleep(0.05)
        seen = {m.data for m in got.messages}
        assert seen == {token}, seen
''')


def test_two_parallel_runs_do_not_hear_each_other(tmp_path):
    test_file = tmp_path / 'test_crosstalk.py'
    test_file.write_text(CROSSTALK_TEST)
    procs = []
    for token in ('run-A', 'run-B'):
        env = {**os.environ, 'RUN_TOKEN': token}
        procs.append(subprocess.Popen(
            [sys.executable, '-m', 'pytest', '-q', '-s', '-p', 'no:cacheprovider', str(test_file),
             '--rootdir', str(tmp_path), '--basetemp', str(tmp_path / token)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=tmp_path))
    outs = [p.communicate(timeout=120)[0] for p in procs]
    for p, out in zip(procs, outs):
        assert p.returncode == 0, out
    domains = [int(re.search(r'DOMAIN (\d+)', o).group(1)) for o in outs]
    assert domains[0] != domains[1]


def test_leases_are_exclusive_and_released():
    with DomainLease(start=10) as a, DomainLease(start=10) as b:
        assert a.domain_id != b.domain_id
        taken = a.domain_id
    with DomainLease(start=10) as c:
        assert c.domain_id == taken


def test_collect_timeout_message_says_what_was_seen(ros_client):
    from std_msgs.msg import String

    from copad_testing.ros import CollectTimeout
    c = ros_client.collect('/copad_test/nothing_here', String)
    with pytest.raises(CollectTimeout) as err:
        c.wait_for(2, timeout=0.3, what='two greetings')
    text = str(err.value)
    assert 'timed out after 0.3 s' in text and '/copad_test/nothing_here' in text
    assert 'two greetings' in text and 'got 0 matching of 0 received' in text
    assert 'publishers on the topic: 0' in text


def test_assertion_helpers_fail_readably():
    from copad_testing import assert_every_agent_predicted, assert_probabilities_sum_to_one
    from copad_testing.frames import straight_line_frames
    from copad_msgs.msg import AgentPrediction, PredictedMode, PredictionArray
    frames = straight_line_frames(3, [1, 2])
    pred = PredictionArray(header=frames[2].header, agents=[AgentPrediction(
        track_id=1, modes=[PredictedMode(probability=0.5)] * 6)])
    with pytest.raises(AssertionError, match=r'missing \[2\]'):
        assert_every_agent_predicted([pred], frames, points=0)
    with pytest.raises(AssertionError, match='sum 3.000000'):
        assert_probabilities_sum_to_one([pred])


def test_readme_example_is_the_file_in_the_suite():
    readme = (ROOT / 'README.md').read_text()
    block = re.search(r'<!-- example-test: tests/test_readme_example.py -->\n```python\n(.*?)```',
                      readme, re.S)
    assert block, 'README has no example-test block'
    assert block.group(1) == (ROOT / 'tests' / 'test_readme_example.py').read_text()
