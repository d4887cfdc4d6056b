"""
Nothing left in /dev/shm: the files of a participant killed with SIGKILL are removed.

Real rclpy processes, started and stopped by the orchestrator's own `NodeProcess`, on
a ROS domain of this test's own. Other tests on the machine make their own Fast DDS
files meanwhile, so every check is restricted to the files our processes made (new
since the test began) and mapped or held open.
"""

import os
import signal
import sys
import time

from cfc_bringup import shm
from cfc_bringup.processes import NodeProcess, stop_all
import pytest

# A participant with a publisher and a subscription on one topic: it sends to every peer
# on the domain (so maps their ports) and reads from them (so maps their segments).
PROBE = """
import sys
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String

rclpy.init()
node = rclpy.create_node(sys.argv[1])
publisher = node.create_publisher(String, 'shm_probe', 10)
node.create_subscription(String, 'shm_probe', lambda message: None, 10)
node.create_timer(0.05, lambda: publisher.publish(String(data='probe')))
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
"""


def snapshot():
    """Return name -> inode of every file in /dev/shm (a recreated name is a new file)."""
    inodes = {}
    for entry in os.scandir(shm.SHM):
        try:
            inodes[entry.path] = entry.inode()
        except FileNotFoundError:
            pass
    return inodes


def made_since(before, files):
    """Return path -> inode of those of ``files`` made since the snapshot ``before``."""
    return {path: inode for path, inode in snapshot().items()
            if path in files and before.get(path) != inode}


def closure(paths):
    """Return every file of the segments and ports of ``paths``."""
    files = set()
    for base in filter(None, map(shm.base_name, paths)):
        files |= shm.companions(base)
    return files


def ports_held(pid):
    """Return the ports process ``pid`` owns: those whose ``_el`` lock it holds open."""
    held = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            target = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if target.startswith(f'{shm.SHM}/{shm.PREFIX}port') and target.endswith('_el'):
            held.add(target[:-len('_el')])
    return held


def start_probe(tmp_path, name, ros_domain):
    return NodeProcess(name, [sys.executable, '-c', PROBE, name], ros_domain.env(),
                       str(tmp_path / f'{name}.log')).start()


def wait_for(predicate, what, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f'gave up waiting: {what}')
        time.sleep(0.1)


def kill(process):
    os.kill(process.pid, signal.SIGKILL)
    process.process.wait(timeout=10)
    assert process.poll() == -signal.SIGKILL


def assert_all_gone(made, in_use=frozenset()):
    """
    Assert that every file of ``made`` (path -> inode) is gone.

    The port pool from 7000 is the same for every domain, so another test's participant
    may take over one of its ports (it then uses it) or make a new file of the same name
    (another inode) meanwhile: those are not ours. ``in_use``: files another process
    mapped when they were removed (kept then).
    """
    left = {path for path, inode in snapshot().items() if made.get(path) == inode}
    foreign = closure(shm._in_use()) | set(in_use)  # our processes are dead by now
    assert not left - foreign, f'left in /dev/shm: {sorted(left - foreign)}'


def test_the_files_of_a_segment_or_port_are_named_after_it():
    port = '/dev/shm/fastrtps_port7000'
    for path in (port, port + '_el', port + '_sl', '/dev/shm/sem.fastrtps_port7000_mutex'):
        assert shm.base_name(path) == port
    assert shm.base_name('/dev/shm/fastrtps_0123456789abcdef_el') == \
        '/dev/shm/fastrtps_0123456789abcdef'
    for other in ('/dev/shm/lttng-ust-wait-6', '/dev/shm/sem.other_mutex',
                  '/tmp/fastrtps_port7000', '/dev/shm/fastrtps_'):
        assert shm.base_name(other) is None
    assert shm.companions(port) == {port, port + '_el', port + '_sl',
                                    '/dev/shm/sem.fastrtps_port7000_mutex'}
    assert shm.remove_unused(['/tmp/not-shared-memory', '/dev/shm/lttng-ust-wait-6']) == []


@pytest.mark.timeout(120)
def test_every_file_of_a_killed_participant_is_removed(tmp_path, ros_domain):
    before = snapshot()
    probe = start_probe(tmp_path, 'victim', ros_domain)
    try:
        # Its segment and both its ports, as the orchestrator notes them while it runs.
        wait_for(lambda: len(ports_held(probe.pid)) == 2
                 and any('_port' not in path for path in shm.files_of(probe.pid)),
                 'the probe maps its segment and two ports')
        noted = shm.files_of(probe.pid)
        own_ports = ports_held(probe.pid)
        kill(probe)
    finally:
        stop_all([probe], sigint_timeout=2.0, sigterm_timeout=2.0)
    made = made_since(before, closure(noted))
    # What the SIGKILL left: the segment, the ports, their locks and their semaphores
    # (which may be older: left by an earlier participant killed on the same port). A
    # port's files are every domain's: another run's participant or its orchestrator's
    # cleanup may take them over or remove them as soon as their owner is dead (seen in
    # the full suite), as the kill tests and the living peer's test allow.
    own = made_since({}, closure(own_ports))
    assert any('_port' not in path for path in made), sorted(made)
    made.update(own)

    # What another process maps is kept: judged as remove_unused judges it, in use just
    # before it or still after (beside stress-ng a file in use at the removal was let go
    # before the check).
    in_use = closure(shm._in_use())
    removed = shm.remove_unused(noted)

    assert set(made) - set(removed) <= in_use | closure(shm._in_use())
    assert_all_gone(made, in_use)


@pytest.mark.timeout(120)
def test_files_a_living_peer_uses_are_kept_until_it_exits(tmp_path, ros_domain):
    before = snapshot()
    peer = start_probe(tmp_path, 'peer', ros_domain)
    victim = start_probe(tmp_path, 'victim', ros_domain)
    try:
        # The victim has found the peer and writes to its ports.
        wait_for(lambda: len(ports_held(peer.pid)) == 2 and len(ports_held(victim.pid)) == 2
                 and ports_held(peer.pid) <= shm.files_of(victim.pid),
                 'the victim maps the ports of the peer')
        noted = shm.files_of(victim.pid)
        kill(victim)

        # The runner's cleanup while the peer lives: what the peer uses stays whole.
        peer_uses = closure(shm.files_of(peer.pid))
        existing = {path for path in peer_uses & closure(noted) if os.path.exists(path)}
        assert ports_held(peer.pid) <= existing
        removed = shm.remove_unused(noted)
        assert not set(removed) & peer_uses
        # Only a port's files may be gone since: named by the port alone, they are every
        # domain's, and Fast DDS in another run's participant may take one over (seen
        # beside another experiment over DDS). The peer's own segments stay whole.
        gone = {path for path in existing if not os.path.exists(path)}
        assert all('_port' in path for path in gone), gone
    finally:
        results = stop_all([peer, victim], sigint_timeout=5.0, sigterm_timeout=5.0)
    assert results['peer'].startswith('SIGINT'), results

    # The peer exited cleanly, but its ports were still counted open by the victim: what
    # both made is removed by the cleanup after the run.
    made = made_since(before, closure(noted))
    shm.remove_unused(noted)
    assert_all_gone(made)
