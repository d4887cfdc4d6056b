"""
Private ROS domain ids for runs and tests, claimed without writing to the file system.

A claim is an abstract Unix socket named after the id; the kernel frees it when the
claiming process exits, so a crashed run leaves nothing behind, and two runs (or test
sessions) on one machine never share a domain.
"""

import os
import random
import socket

# Fast DDS port arithmetic keeps ids 0..101 safe on one host; 0 is the default domain
# that other ROS software on the machine uses, so runs stay off it.
FIRST_ID = 1
LAST_ID = 101


class DomainClaim:
    """A ROS domain id held for as long as this object is open."""

    def __init__(self, domain_id, sock):
        self.domain_id = domain_id
        self._sock = sock

    def env(self, base=None):
        """Return an environment for child processes that keeps them on this domain."""
        env = dict(os.environ if base is None else base)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.pop('ROS_LOCALHOST_ONLY', None)
        return env

    def release(self):
        self._sock.close()


def claim_domain(domain_id=None):
    """
    Claim a free domain id in [FIRST_ID, LAST_ID], or exactly ``domain_id``.

    Raises
    ------
    RuntimeError
        If none is free, or ``domain_id`` is held by another run.

    """
    if domain_id is not None:
        ids = [domain_id]
    else:
        ids = list(range(FIRST_ID, LAST_ID + 1))
        random.shuffle(ids)
    for domain_id in ids:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.bind(f'\0cfc-ros-domain-{domain_id}')
        except OSError:
            sock.close()
            continue
        return DomainClaim(domain_id, sock)
    if len(ids) == 1:
        raise RuntimeError(f'ROS domain id {ids[0]} is in use by another cfc run')
    raise RuntimeError(f'no free ROS domain id in {FIRST_ID}..{LAST_ID}')
