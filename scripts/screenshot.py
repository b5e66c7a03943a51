#!/usr/bin/env python3
"""make screenshot: the shipped RViz config in real RViz during a replay of the demo bag.

Starts a ROS master, ``semantic_mapping.launch`` as ``make demo`` runs it (``use_sim_time``,
the ground-truth detector), Xvfb and RViz with ``config/semantic_mapping.rviz``, plays the bag,
waits until the map has settled and every display has data, takes a screenshot of RViz's window
and checks it (``support.rviz_view``: fixed frame ``map``, no display in error, every display
with data, tf map -> camera, the map's class colours in the 3D view, the detection image shown).

Writes ``demo_output/rviz/rviz.png`` (full size) and ``status.json`` (RViz's display tree);
``--docs`` also writes the README's copy, ``docs/rviz.png``. Exit status 1 when a check fails.
Needs ``rviz``, ``python3-rviz`` and ``xvfb`` (``make screenshot`` installs them).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'test'))      # the development tooling, test/support

from support import bags  # noqa: E402
from support.pictures import docs_picture  # noqa: E402
from support.rviz_view import capture, check_capture  # noqa: E402
from support.session import RosSession  # noqa: E402

OUT = os.path.join(ROOT, 'demo_output', 'rviz')


def log(msg: str) -> None:
    print('[screenshot %s] %s' % (time.strftime('%H:%M:%S'), msg), flush=True)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument('--bag', help="a simulator bag (default: make demo's, recorded if missing)")
    ap.add_argument('--rate', type=float, default=1.0, help='rosbag play rate')
    ap.add_argument('--seconds', type=float, default=0.0,
                    help="play only the bag's first seconds (0 = all)")
    ap.add_argument('--out', default=OUT, help='where rviz.png and status.json go')
    ap.add_argument('--docs', action='store_true', help="also write the README's docs/rviz.png")
    ap.add_argument('--keep-logs', action='store_true', help='keep ROS_HOME and the node logs')
    args = ap.parse_args(argv)
    bag = os.path.abspath(args.bag) if args.bag else bags.sim_bag(
        os.path.join(ROOT, 'demo_output', 'cache'), *bags.DEMO_BAG, quiet=False, timeout=1800)
    with RosSession(keep_logs=args.keep_logs) as ros:
        log('ROS master on %s (ROS_HOME %s)' % (ros.uri, ros.home))
        ros.launch('semantic_mapping', 'semantic_mapping.launch',
                   ['use_sim_time:=true', 'backend:=ground_truth'])
        try:
            ros.wait_for_nodes(['/detection', '/mapping', '/world'], timeout=90)
            cap = capture(ros, bag, args.out, rate=args.rate, play_seconds=args.seconds, log=log)
        except (RuntimeError, TimeoutError) as exc:
            print('screenshot FAILED: %s' % exc, file=sys.stderr)
            return 1
        finally:
            import rospy
            rospy.signal_shutdown('screenshot taken')
    checks = check_capture(cap)
    for name, ok, detail in checks:
        print('  [%s] %-32s %s' % ('ok' if ok else 'FAIL', name, detail))
    with open(os.path.join(args.out, 'checks.json'), 'w', encoding='utf-8') as f:
        json.dump({'bag': os.path.relpath(bag, ROOT), 'rate': args.rate, 'objects': cap.n_objects,
                   'confirmed_labels': cap.labels, 'waited_for_data_s': round(cap.waited, 1),
                   'checks': [{'name': n, 'ok': ok, 'detail': d} for n, ok, d in checks]},
                  f, indent=1)
    log('screenshot %s (%d objects in the map)' % (os.path.relpath(cap.png, ROOT), cap.n_objects))
    if args.docs:
        log('README copy %s' % os.path.relpath(docs_picture(cap.png, 'rviz.png'), ROOT))
    return 0 if all(ok for _, ok, _ in checks) else 1


if __name__ == '__main__':
    sys.exit(main())
