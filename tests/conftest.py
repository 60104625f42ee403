"""Session-wide test set-up: the network rule and a private ROS domain per test."""
import itertools
import os

import pytest

_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
# Domains 1..100 are shared out between the pytest-xdist workers; 0 (the default) is never used.
_DOMAINS = 100
_domain_counter = itertools.count()


def pytest_configure(config):
    os.environ.setdefault(_RANGE, 'LOCALHOST')
    if os.environ[_RANGE] != 'LOCALHOST':
        pytest.exit(f'{_RANGE}={os.environ[_RANGE]!r}: tests run only with LOCALHOST', returncode=4)


@pytest.fixture
def ros_domain_id(monkeypatch):
    """Return a ROS_DOMAIN_ID in 1..100 that no concurrently running test of the session shares.

    Each xdist worker owns a contiguous block of domains and tests within a worker run one after
    another, so a counter within the block suffices. The id is also set in os.environ for the
    test's duration, so child processes and ``rclpy.init()`` pick it up.
    """
    workers = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
    worker = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0').removeprefix('gw'))
    block = _DOMAINS // workers
    domain = 1 + worker * block + next(_domain_counter) % block
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    return domain
