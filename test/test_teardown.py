"""DDS on a busy machine: a bounded teardown, a quiet graph first, a start request resent."""

import subprocess
import sys
import textwrap
import time

from cfc_bringup.client import wait_for_quiet_graph
import pytest


def run(body):
    script = ('import time\nfrom cfc_common.teardown import bounded_teardown\n'
              + textwrap.dedent(body) + "print('after', flush=True)\n")
    return subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=60)


def test_a_teardown_that_holds_the_gil_past_its_bound_ends_the_process_with_its_code():
    # A busy loop in C that never releases the GIL, as rmw_destroy_node's livelock does:
    # re.match of a catastrophic pattern, with no Python-level handler able to run.
    done = run("""
        import re
        print('said', flush=False)
        with bounded_teardown(0.5, code=3):
            re.match(r'(a+)+$', 'a' * 40 + 'b')
    """)
    # The code it was meant to exit with; what it had said is out, nothing more.
    assert (done.returncode, done.stdout, done.stderr) == (3, 'said\n', '')


def test_a_teardown_within_its_bound_leaves_the_process_to_go_on():
    done = run("""
        with bounded_teardown(5.0):
            time.sleep(0.1)
        time.sleep(6.0)  # past the bound: the watchdog was cancelled on leaving
    """)
    assert (done.returncode, done.stdout, done.stderr) == (0, 'after\n', '')


class Graph:
    """A node's graph as `wait_for_quiet_graph` reads it, changing until ``settles``."""

    def __init__(self, settles):
        self.settles = settles
        self.started = time.monotonic()

    def get_topic_names_and_types(self):
        changing = time.monotonic() - self.started < self.settles
        return [('/a', ['std_msgs/msg/Empty'])] + (
            [(f'/t{time.monotonic_ns()}', ['std_msgs/msg/Empty'])] if changing else [])

    def count_publishers(self, topic):
        return 1

    def count_subscribers(self, topic):
        return 0


def test_the_client_waits_until_the_graph_is_quiet_then_goes():
    started = time.monotonic()
    wait_for_quiet_graph(Graph(settles=0.3), quiet=0.2, limit=5.0)
    took = time.monotonic() - started
    assert 0.5 <= took < 5.0  # 0.3 s of changes, then 0.2 s quiet


def test_a_graph_that_never_settles_is_waited_for_no_longer_than_the_limit():
    started = time.monotonic()
    wait_for_quiet_graph(Graph(settles=1e9), quiet=0.2, limit=1.0)
    assert 1.0 <= time.monotonic() - started < 4.0


class Future:
    def __init__(self, answer=None):
        self.answer = answer

    def done(self):
        return self.answer is not None

    def result(self):
        return self.answer


class LosingClient:
    """A service whose first ``lost`` responses are sent before the client's reader matched."""

    def __init__(self, lost):
        self.lost, self.calls, self.removed = lost, [], []

    def call_async(self, request):
        future = Future(None if len(self.calls) < self.lost else f'answer {len(self.calls)}')
        self.calls.append(future)
        return future

    def remove_pending_request(self, future):
        self.removed.append(future)


class Spinner:
    def _check(self):
        pass

    def _spin(self, seconds):
        time.sleep(seconds)


def test_an_idempotent_start_is_sent_again_until_one_is_answered(monkeypatch):
    from cfc_bringup import readiness
    monkeypatch.setattr(readiness, 'CALL_TIMEOUT', 10.0)
    client = LosingClient(lost=2)
    answer = readiness.Readiness._call(Spinner(), client, object(), 'the start', resend=0.2)
    assert answer == 'answer 2' and len(client.calls) == 3
    assert client.removed == client.calls[:2]  # the unanswered ones are given up


def test_a_call_that_is_not_idempotent_goes_once_and_fails_after_its_timeout(monkeypatch):
    from cfc_bringup import readiness
    monkeypatch.setattr(readiness, 'CALL_TIMEOUT', 0.5)
    client = LosingClient(lost=1)
    with pytest.raises(RuntimeError, match='the change did not answer in 0.5 s'):
        readiness.Readiness._call(Spinner(), client, object(), 'the change')
    assert len(client.calls) == 1


SUBSCRIBER = """
import rclpy, sys
from std_msgs.msg import Int32
rclpy.init(domain_id=int(sys.argv[1]))
node = rclpy.create_node('flush_listener')
node.create_subscription(Int32, '/flushed', lambda message: None, 100)
print('ready', flush=True)
rclpy.spin(node)
"""


@pytest.mark.timeout(120)
def test_a_stopping_node_waits_for_its_subscribers_acknowledgements_within_a_bound(
        ros_domain):
    import signal

    from cfc_common.node_main import flush
    import rclpy
    from std_msgs.msg import Int32

    listener = subprocess.Popen([sys.executable, '-c', SUBSCRIBER, str(ros_domain.domain_id)],
                                stdout=subprocess.PIPE, text=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain.domain_id)
    node = rclpy.create_node('flush_talker', context=context)
    try:
        # Fast DDS writes its own log lines to stdout (a shared-memory port another
        # domain's participant holds, on a busy machine): read past them to 'ready'.
        lines = iter(listener.stdout.readline, '')
        assert 'ready\n' in lines, 'the listener ended before it was ready'
        publisher = node.create_publisher(Int32, '/flushed', 100)  # reliable, volatile
        deadline = time.monotonic() + 30.0
        while publisher.get_subscription_count() == 0:
            assert time.monotonic() < deadline, 'the listener never matched'
            time.sleep(0.05)
        for number in range(50):
            publisher.publish(Int32(data=number))
        assert flush([node], limit=10.0) == []  # every message acknowledged
        # A subscriber that cannot answer (stopped: its DDS threads too) holds the
        # publisher, and the stopping node, for the bound and no longer.
        listener.send_signal(signal.SIGSTOP)
        for number in range(50):
            publisher.publish(Int32(data=number))
        started = time.monotonic()
        assert flush([node], limit=1.0) == ['/flushed']  # the one with a data reader
        assert 1.0 <= time.monotonic() - started < 3.0
        listener.send_signal(signal.SIGCONT)  # caught up, it acknowledges what it missed
        assert flush([node], limit=10.0) == []
    finally:
        listener.send_signal(signal.SIGCONT)
        listener.kill()
        listener.wait()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


THREADS = """
import threading, time
for _ in range(3):
    threading.Thread(target=time.sleep, args=(60,), daemon=True).start()
print('ready', flush=True)
time.sleep(60)
"""


def test_a_lowered_process_has_every_thread_lowered(tmp_path):
    # Linux keeps a nice value per thread: the recorder's DDS threads, started before the
    # run is ready, must yield too (cfc_bringup.processes.NodeProcess.lower_priority).
    import os

    from cfc_bringup.processes import NodeProcess, stop_all

    process = NodeProcess('threads', [sys.executable, '-u', '-c', THREADS], dict(os.environ),
                          str(tmp_path / 'threads.log'), niceness=7)
    process.start()
    try:
        deadline = time.monotonic() + 60
        while 'ready' not in (tmp_path / 'threads.log').read_text():
            assert time.monotonic() < deadline and process.poll() is None
            time.sleep(0.05)
        task = f'/proc/{process.pid}/task'

        def nice_values():  # field 19 of /proc/<pid>/task/<tid>/stat, after the name
            return [int(open(f'{task}/{tid}/stat').read().rsplit(')', 1)[1].split()[16])
                    for tid in os.listdir(task)]
        base = os.getpriority(os.PRIO_PROCESS, 0)
        assert nice_values() == [base] * 4  # started at the orchestrator's own priority
        assert process.lower_priority() == 4
        assert nice_values() == [min(base + 7, 19)] * 4
    finally:
        stop_all([process], sigint_timeout=1.0)
