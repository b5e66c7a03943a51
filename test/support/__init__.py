"""Development tooling of the source tree: what the tests, ``scripts/`` (demo, stress) and
``bench/`` share to drive the live pipeline. Not part of the installed package: it runs the
repository's own ``tools/`` and ``config/`` and caches recordings inside the repository.

- :mod:`support.session`: a private ROS master and every process started against it.
- :mod:`support.world_client`: the world node's services as navigation code calls them.
- :mod:`support.bags`: simulator and RGB-D-folder bags, recorded once into a cache directory.
- :mod:`support.reliability`: the fault and load tooling (nodes in their own roslaunch,
  SIGKILL, load clients, log scan, consistency checks, memory sampling).
- :mod:`support.testing`: ROS-free synthetic inputs (box surfaces).
- :mod:`support.readme`: generated sections of README.md.

Importing: put ``<repository>/test`` on ``sys.path`` from the caller's own location, then
``from support import ...``: ``test/unit/conftest.py`` does it for the unit tests, each rostest,
``scripts/*.py`` and ``bench/`` scripts at their top.
"""

import os

#: the repository (this package lives in <ROOT>/test/support)
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
#: what goes on sys.path to import this package
TEST_DIR = os.path.join(ROOT, 'test')
