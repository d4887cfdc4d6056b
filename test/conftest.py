"""Test-wide fixtures: every DDS participant of a test runs on a domain of its own."""

import os

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The tools (cfc_bringup, installed) find config/ and runs/ through CFC_HOME.
os.environ['CFC_HOME'] = TOP

from cfc_bringup.domain import claim_domain  # noqa: E402, I100
import pytest  # noqa: E402, I100

# Discovery stays on this machine for every participant the tests create, in this process
# and in the processes it starts.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)


@pytest.fixture
def ros_domain():
    """Claim a ROS domain id for this test alone; release it when the test ends."""
    claim = claim_domain()
    yield claim
    claim.release()
