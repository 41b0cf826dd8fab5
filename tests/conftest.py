"""Test-session isolation for everything that touches DDS.

Each pytest session picks its own ROS_DOMAIN_ID (from its process id, so two runs on
one machine differ) and keeps discovery on this host. Subprocesses inherit both.
"""

import os

import pytest


def _pick_domain_id() -> int:
    # Domains 1..100 keep Fast DDS's port formula inside the valid range; 0 is the
    # default a user's own shell is most likely on, so never use it here.
    return 1 + os.getpid() % 100


os.environ['ROS_DOMAIN_ID'] = os.environ.get('ELBOW_TEST_DOMAIN_ID', str(_pick_domain_id()))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    return int(os.environ['ROS_DOMAIN_ID'])
