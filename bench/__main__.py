"""make bench: run every bench/bench_*.py in turn (each writes bench/out/<name>.json)."""

import glob
import os
import runpy
import sys

here = os.path.dirname(os.path.abspath(__file__))
names = sys.argv[1:] or sorted(os.path.basename(p)[:-3] for p in glob.glob(os.path.join(here, 'bench_*.py')))
if not names:
    sys.exit('no benchmarks in %s' % here)
for name in names:
    print('== %s' % name, flush=True)
    runpy.run_path(os.path.join(here, name + '.py'), run_name='__main__')
