"""copad_launch.supervisor and the copad-launch process tree (ROS-free children)."""
import io
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

from copad_launch.supervisor import ChildSpec, Supervisor
from copad_testing import pid_exists, wait_until

SLEEPER = [sys.executable, '-c', textwrap.dedent('''
    import signal, sys, time
    signal.signal(signal.SIGINT, lambda *a: (print("clean exit", flush=True), sys.exit(0)))
    print("up", flush=True)
    while True: time.sleep(0.05)
''')]
CRASHER = [sys.executable, '-c', 'import sys; print("boom", flush=True); sys.exit(3)']


def run_in_thread(sup):
    result = {}
    t = threading.Thread(target=lambda: result.setdefault('code', sup.run()), daemon=True)
    t.start()
    return t, result


def test_children_get_prefixed_output_and_stop_cleanly_on_request():
    out = io.StringIO()
    sup = Supervisor([ChildSpec('a', SLEEPER), ChildSpec('b', SLEEPER)], out=out, color=False)
    t, result = run_in_thread(sup)
    assert wait_until(lambda: out.getvalue().count('up') == 2, 10)
    pids = [c.pid for c in sup.children]
    sup.request_stop()
    t.join(15)
    assert result['code'] == 0
    text = out.getvalue()
    assert '[a] up' in text and '[b] clean exit' in text
    assert not any(pid_exists(p) for p in pids)


def test_crashed_child_is_reported_and_others_reaped():
    out = io.StringIO()
    sup = Supervisor([ChildSpec('node', SLEEPER), ChildSpec('bad', CRASHER)], out=out, color=False)
    t, result = run_in_thread(sup)
    t.join(20)
    assert result['code'] == 1
    assert 'bad' in out.getvalue() and 'died with exit code 3' in out.getvalue()
    assert not pid_exists(sup.children[0].pid)


def test_restart_with_backoff_is_counted():
    out = io.StringIO()
    sup = Supervisor([ChildSpec('bad', CRASHER)], restart=True, max_restarts=2, backoff_s=0.2,
                     out=out, color=False)
    t0 = time.monotonic()
    t, result = run_in_thread(sup)
    t.join(20)
    elapsed = time.monotonic() - t0
    assert result['code'] == 1                       # gave up after 2 restarts
    assert sup.children[0].restarts == 2
    assert sup.children[0].exit_codes == [3, 3, 3]
    assert elapsed >= 0.2 + 0.4                      # backoff doubled: 0.2 s then 0.4 s
    assert 'restart 2/2' in out.getvalue()


def test_oneshot_child_finishing_stops_everything():
    done = [sys.executable, '-c', 'import time; time.sleep(0.3)']
    sup = Supervisor([ChildSpec('node', SLEEPER),
                      ChildSpec('play', done, oneshot=True, stop_all_when_done=True)],
                     out=io.StringIO(), color=False)
    t, result = run_in_thread(sup)
    t.join(20)
    assert result['code'] == 0 and not sup.children[0].running()


LAUNCH_SCRIPT = textwrap.dedent('''
    import sys
    from copad_launch.supervisor import ChildSpec, Supervisor
    sleeper = {sleeper!r}
    sys.exit(Supervisor([ChildSpec('a', sleeper), ChildSpec('b', sleeper)], color=False).run())
''')


def _launch_tree(tmp_path):
    script = tmp_path / 'launch.py'
    script.write_text(LAUNCH_SCRIPT.format(sleeper=SLEEPER))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    pids = []
    for line in proc.stdout:
        if 'started' in line:
            pids.append(int(line.split('pid ')[1].rstrip(')\n')))
        if len(pids) == 2:
            break
    return proc, pids


def test_sigterm_to_the_launcher_is_forwarded_and_children_reaped(tmp_path):
    proc, pids = _launch_tree(tmp_path)
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.wait(20) == 0
    assert not any(pid_exists(p) for p in pids)


def test_kill_9_of_the_launcher_leaves_no_child(tmp_path):
    proc, pids = _launch_tree(tmp_path)
    assert all(pid_exists(p) for p in pids)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    # The parent-death signal ends the children although nobody could forward anything.
    assert wait_until(lambda: not any(pid_exists(p) for p in pids), 10), pids


def test_kill_9_of_a_child_is_reported(tmp_path):
    out = io.StringIO()
    sup = Supervisor([ChildSpec('victim', SLEEPER), ChildSpec('other', SLEEPER)], out=out,
                     color=False)
    t, result = run_in_thread(sup)
    assert wait_until(lambda: out.getvalue().count('up') == 2, 10)
    os.kill(sup.children[0].pid, signal.SIGKILL)
    t.join(20)
    assert result['code'] == 1
    assert 'victim' in out.getvalue() and 'exit code -9' in out.getvalue()
    assert not pid_exists(sup.children[1].pid)


def test_ros2_launch_file_compiles():
    """Only compiled: launch/launch_ros are not installable here (README says so)."""
    import ast
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / 'launch' / 'copad.launch.py'
    tree = ast.parse(path.read_text(), str(path))
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in names
