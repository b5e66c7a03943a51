"""Unit tests run without a ROS master. Generated messages come from the catkin workspace
(run through scripts/rosenv.sh, as make test does)."""

import os
import sys

import pytest

from semantic_mapping.paths import shared_path

# the development tooling shared with scripts/ and bench/ (test/support, imported as `support`)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.realpath(__file__))))

# Open3D's multi-threaded outlier removal does not give the same cloud twice; the nodes (launch
# files) and tools run it with one OpenMP thread, and so do the tests (set before Open3D loads).
os.environ.setdefault('OMP_NUM_THREADS', '1')


def require_shared(*parts: str) -> str:
    """Path of a shared file (:func:`semantic_mapping.paths.shared_path`); skipped when absent,
    except under CI (CI=true) where it fails."""
    path = shared_path(*parts)
    if not os.path.exists(path):
        if os.environ.get('CI', '').lower() == 'true':
            pytest.fail('shared test data missing: %s (set SEMANTIC_MAPPING_SHARED)' % path)
        pytest.skip('shared test data not found: %s' % path)
    return path


@pytest.fixture
def wall_rostime():
    """rospy.Time.now() without a node (wall time), restored afterwards."""
    import rospy.rostime
    before = rospy.rostime.is_rostime_initialized()
    rospy.rostime.set_rostime_initialized(True)
    yield
    rospy.rostime.set_rostime_initialized(before)
