import time, pytest
from copad_bag import topics as T
pytestmark = pytest.mark.integration
def test_x(ros_isolation, ros_client, tiny_bag):
    from copad_msgs.msg import TrackArray
    t0=time.monotonic()
    c = ros_client.collect(T.VEHICLE_TRACKS, TrackArray)
    p = ros_isolation.processes.python('player', ['-m','copad_bag.cli','play',str(tiny_bag),'--rate','5','--wait-for-subscribers','1','--topics',T.VEHICLE_TRACKS])
    c.wait_for(1, timeout=30); t1=time.monotonic()
    c.wait_for(60, timeout=30); t2=time.monotonic()
    p.popen.wait(); t3=time.monotonic()
    print('first', t1-t0, 'all', t2-t0, 'exit', t3-t0)
