"""Test-suite wide set-up.

DDS isolation happens here, before any test imports rclpy: every pytest run takes a ROS domain of its
own and discovery stays on localhost, so concurrent runs on one machine never see each other's topics.
The domain is claimed with an exclusive lock file (held for the whole run), so two runs cannot pick the
same one; RUKF_TEST_DOMAIN_ID forces a domain instead.

The tiers (markers slow, integration, fuzz) are given per module from the table in tiers.py, at collection.
"""
import fcntl
import os
import tempfile

import pytest
import tiers

# Fast DDS derives UDP ports from the domain id; ids up to 101 keep them below Linux's ephemeral range.
_DOMAIN_IDS = range(1, 102)
_LOCK_DIR = os.path.join(tempfile.gettempdir(), 'rukf_ros_test_domains')


def _claim_domain_id():
    os.makedirs(_LOCK_DIR, exist_ok=True)
    start = os.getpid() % len(_DOMAIN_IDS)
    for offset in range(len(_DOMAIN_IDS)):
        domain_id = _DOMAIN_IDS[(start + offset) % len(_DOMAIN_IDS)]
        handle = open(os.path.join(_LOCK_DIR, f'{domain_id}.lock'), 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain_id, handle  # the handle keeps the lock until this process exits
    raise RuntimeError(f'no free ROS domain id for the tests: all of {_DOMAIN_IDS} are locked in {_LOCK_DIR}')


if 'RUKF_TEST_DOMAIN_ID' in os.environ:
    os.environ['ROS_DOMAIN_ID'] = os.environ['RUKF_TEST_DOMAIN_ID']
else:
    _domain_id, _domain_lock = _claim_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(_domain_id)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='rukf_test_roslog_'))
os.environ.setdefault('MPLBACKEND', 'Agg')


@pytest.fixture
def ros_context():
    """A fresh rclpy context for one test, always shut down."""
    from ros_helpers import context_scope  # imported here: rclpy must load after the environment above
    with context_scope() as context:
        yield context


def pytest_collection_modifyitems(config, items):
    """Marks each test with its tier markers from tiers.py (by module, plus the single slow tests)."""
    for item in items:
        for name in tiers.markers_of(item.path.stem, getattr(item, 'originalname', None) or item.name):
            item.add_marker(name)
