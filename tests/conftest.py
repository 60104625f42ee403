"""Session-wide test set-up: the network rule, the test tiers and a private ROS domain per test."""
import os
import sys

import pytest
from hypothesis import HealthCheck, settings

_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
TIERS = ('unit', 'node', 'system')

# Property-based tests are bounded so the tiers stay fast: a test may lower max_examples, not raise it.
# No deadline (the machine is shared and noisy); no example database in the checkout; in CI the
# examples are derandomized so a failure there reproduces here with HYPOTHESIS_PROFILE=ci.
settings.register_profile('dev', max_examples=50, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile('ci', parent=settings.get_profile('dev'), derandomize=True)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'ci' if os.environ.get('CI') else 'dev'))


def pytest_configure(config):
    os.environ.setdefault(_RANGE, 'LOCALHOST')
    if os.environ[_RANGE] != 'LOCALHOST':
        pytest.exit(f'{_RANGE}={os.environ[_RANGE]!r}: tests run only with LOCALHOST', returncode=4)


def pytest_collection_modifyitems(config, items):
    """Every test belongs to exactly one tier (pytest.ini): a module's ``pytestmark`` or its own marker."""
    wrong = [f'{item.nodeid}: {tiers or "none"}' for item in items
             if len(tiers := sorted({m.name for m in item.iter_markers() if m.name in TIERS})) != 1]
    if wrong:
        raise pytest.UsageError('each test needs exactly one tier marker (unit, node, system):\n  ' + '\n  '.join(wrong))


def pytest_ignore_collect(collection_path, config):
    """``-m unit`` does not even import a test module that has no unit test, so that the check below holds."""
    if config.option.markexpr == 'unit' and collection_path.suffix == '.py' and collection_path.name.startswith('test_'):
        return 'pytest.mark.unit' not in collection_path.read_text()
    return None


def pytest_sessionfinish(session, exitstatus):
    """The unit tier never loads rclpy: a run of ``-m unit`` that imported it fails (with ``-n``, a worker
    that imported it tells the controlling process, which fails the run)."""
    config = session.config
    if config.option.markexpr != 'unit':
        return
    worker = getattr(config, 'workeroutput', None)
    if worker is not None:
        worker['imported_rclpy'] = 'rclpy' in sys.modules
    elif ('rclpy' in sys.modules or getattr(config, '_workers_imported_rclpy', False)) and exitstatus == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
        print('\nthe unit tier imported rclpy: move the test that needs it to the node tier', file=sys.stderr)


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """pytest-xdist: a worker of ``-m unit -n N`` is done; remember whether it imported rclpy."""
    if getattr(node, 'workeroutput', {}).get('imported_rclpy'):
        node.config._workers_imported_rclpy = True


@pytest.fixture
def ros_domain_id(monkeypatch):
    """Return a ROS_DOMAIN_ID in 1..100 that no other test, test session or graph run on this host holds.

    The domain is claimed with a lock file (vs_graph.domains) for the test's duration, so concurrent
    sessions (two checkouts, CI beside a developer) never see each other's nodes. It is also set in
    os.environ for the test's duration, so child processes and ``rclpy.init()`` pick it up.
    """
    from vs_graph import domains

    claimed, locks = domains.claim(1, domains.TEST_DOMAINS)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(claimed[0]))
    try:
        yield claimed[0]
    finally:
        for fh in locks:
            fh.close()
