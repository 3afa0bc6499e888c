"""copad_msgs_py.stop.StopRequest: an Event-like stop flag that signal handlers may set."""
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

from copad_msgs_py.stop import StopRequest


def test_set_from_another_thread_wakes_a_waiter():
    stop = StopRequest()
    assert not stop.is_set() and stop.wait(0.01) is False
    threading.Timer(0.1, stop.set).start()
    t0 = time.monotonic()
    assert stop.wait(30) is True
    assert time.monotonic() - t0 < 20          # woken by set(), not by the 30 s timeout
    assert stop.is_set() and stop.wait(0) is True


def test_sigterm_sets_it_and_restore_puts_the_old_handler_back():
    before = signal.getsignal(signal.SIGTERM)
    stop = StopRequest().install()
    try:
        assert signal.getsignal(signal.SIGTERM) is not before
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.wait(10) and stop.signal == signal.SIGTERM
    finally:
        stop.restore()
    assert signal.getsignal(signal.SIGTERM) is before


def test_closed_request_waits_like_a_timeout():
    stop = StopRequest()
    stop.close()
    assert stop.wait(0.01) is False
    stop.set()                                   # nothing to wake; still recorded
    assert stop.is_set()


# A signal handler runs between bytecodes of the main thread, also *inside* wait(). With a
# threading.Event as the flag, set() in the handler can then wait for the Event's lock that its
# own thread holds (a hang; with repeated signals, nested handlers until a RecursionError). This
# child takes thousands of signals inside wait() and must simply finish.
HAMMER = textwrap.dedent('''
    import signal, time
    from copad_msgs_py.stop import StopRequest
    stop = StopRequest()
    signal.signal(signal.SIGALRM, lambda *a: stop.set())
    signal.setitimer(signal.ITIMER_REAL, 0.0003, 0.0003)
    t0 = time.monotonic(); woken = 0
    while time.monotonic() - t0 < 3:
        woken += stop.wait(0.0001)
        stop._flag = False                       # re-arm for the next signal
    signal.setitimer(signal.ITIMER_REAL, 0)
    print('woken', woken, flush=True)
''')


def test_signals_inside_wait_never_hang_the_waiter():
    done = subprocess.run([sys.executable, '-c', HAMMER], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    assert int(done.stdout.split()[1]) > 100, done.stdout
