"""make bench: run every bench/bench_*.py (or the ones named) in turn, each in its own process
with a time limit, then write bench/results.json, bench/results.md, bench/plots/*.png and the
README table (:mod:`bench.report`).

  python -m bench [bench_world bench_e2e ...] [--timeout S] [--report-only] [--no-readme] [--keep]

A script that fails or runs past its limit is recorded as such (bench/out/status.json, its log in
bench/out/<name>.log) and the others still run. Exit status 1 when any script failed.
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import threading
import time

here = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.dirname(here), os.path.join(os.path.dirname(here), 'test')]

from bench import report  # noqa: E402
from bench.common import OUT_DIR  # noqa: E402
from support.session import end_process_group  # noqa: E402

#: seconds each script may run (the whole suite takes about half an hour on the 2-core dev machine)
LIMITS = {'bench_e2e': 660.0, 'bench_model': 300.0, 'bench_building': 420.0,
          'bench_world': 480.0, 'bench_messages': 300.0}
DEFAULT_LIMIT = 180.0


def run_script(name: str, limit: float) -> dict:
    """Run bench/<name>.py; its output goes to the terminal and bench/out/<name>.log."""
    os.makedirs(OUT_DIR, exist_ok=True)
    result_file = os.path.join(OUT_DIR, name + '.json')
    if os.path.exists(result_file):     # a failed run must not leave the previous results behind
        os.remove(result_file)
    log_path = os.path.join(OUT_DIR, name + '.log')
    t0 = time.monotonic()
    tail = []
    with open(log_path, 'w') as log:
        p = subprocess.Popen([sys.executable, '-u', os.path.join(here, name + '.py')],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             start_new_session=True, cwd=os.path.dirname(here))

        def copy():
            for raw in p.stdout:
                line = raw.decode('utf-8', 'replace')
                sys.stdout.write(line)
                sys.stdout.flush()
                log.write(line)
                tail.append(line)
                del tail[:-20]
        reader = threading.Thread(target=copy, daemon=True)
        reader.start()
        status = 'ok'
        try:
            rc = p.wait(limit)
        except subprocess.TimeoutExpired:
            status = 'timeout'
            # SIGINT first: the script's context managers end what it started (ROS sessions)
            rc = end_process_group(p, int_timeout=30.0, term_timeout=5.0)
        reader.join(5.0)
    seconds = time.monotonic() - t0
    if status == 'ok' and rc != 0:
        status = 'failed'
    if status == 'ok' and not os.path.exists(result_file):
        status = 'failed'
        tail.append('exited 0 but wrote no %s' % result_file)
    st = {'status': status, 'rc': rc, 'seconds': round(seconds, 1),
          'started': time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(time.time() - seconds)),
          'log': os.path.relpath(log_path, os.path.dirname(here))}
    if status != 'ok':
        st['error'] = ('ran past its %.0f s limit; ' % limit if status == 'timeout' else '') + \
            ''.join(tail[-5:]).strip()
    return st


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('names', nargs='*', help='scripts to run (default: every bench/bench_*.py)')
    ap.add_argument('--timeout', type=float, help='seconds per script (default: %g, bench_e2e %g)'
                    % (DEFAULT_LIMIT, LIMITS['bench_e2e']))
    ap.add_argument('--report-only', action='store_true', help='only regenerate the report')
    ap.add_argument('--no-readme', action='store_true', help='leave README.md as it is')
    ap.add_argument('--keep', action='store_true',
                    help='keep the results.json records of the scripts not run (or not in '
                         'bench/out/) instead of reporting them "not measured"')
    args = ap.parse_args()
    names = [n[:-3] if n.endswith('.py') else n for n in args.names] or sorted(
        os.path.basename(p)[:-3] for p in glob.glob(os.path.join(here, 'bench_*.py')))
    missing = [n for n in names if not os.path.exists(os.path.join(here, n + '.py'))]
    if missing:
        sys.exit('no such benchmark: %s' % ', '.join(missing))
    status_path = os.path.join(OUT_DIR, report.STATUS_FILE)
    status = {}
    if os.path.exists(status_path):
        with open(status_path) as f:
            status = json.load(f)
    t_all = time.monotonic()
    if not args.report_only:
        for name in names:
            print('== %s' % name, flush=True)
            status[name] = run_script(name, args.timeout or LIMITS.get(name, DEFAULT_LIMIT))
            print('== %s: %s in %.0f s' % (name, status[name]['status'], status[name]['seconds']),
                  flush=True)
            os.makedirs(OUT_DIR, exist_ok=True)
            with open(status_path, 'w') as f:
                json.dump(status, f, indent=1)
        print('== all benchmarks: %.0f s' % (time.monotonic() - t_all), flush=True)
    res = report.write_report(readme=None if args.no_readme
                              else os.path.join(report.ROOT, 'README.md'), keep=args.keep)
    report.print_summary(res)
    return 1 if any(status.get(n, {}).get('status') not in (None, 'ok') for n in names) else 0


if __name__ == '__main__':
    sys.exit(main())
