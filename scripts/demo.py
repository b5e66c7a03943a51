#!/usr/bin/env python3
"""make demo: the whole pipeline on a replayed bag, live, on a private ROS master.

Default (the built-in simulator): records the ``lab`` scene into a bag once (cached in
``demo_output/cache/``, with its ground truth), starts a ROS master, ``roslaunch``es
``semantic_mapping.launch`` (detection with the ground-truth backend, mapping, world) with
``use_sim_time``, plays the bag with ``rosbag play --clock``, waits until the map stops changing,
saves it through ``/world/save_map`` (``demo_output/map/``), asks ``/world/query_objects`` for the
confirmed objects near a point as navigation code would, and evaluates the map against the
ground truth (thesis chapter 7; table on the terminal, ``demo_output/report/``).

``--model M.onnx --frames DIR`` runs the real YOLOv8-seg detector on a folder of real RGB-D
frames instead (7-Scenes or TUM layout, converted to a bag with ``tools/frames_to_bag``): the
map, the object list and a top-down picture (``demo_output/report/topdown.png``); there is no
ground truth to score against.

Every process started here ends when the demo ends (also on Ctrl-C or an error).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from typing import List, Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'test'))      # the development tooling, test/support

from support import bags  # noqa: E402
from support.pictures import docs_picture  # noqa: E402
from support.readme import update_section  # noqa: E402
from support.session import RosSession  # noqa: E402
from support.world_client import WorldClient  # noqa: E402

OUT = os.path.join(ROOT, 'demo_output')
CACHE = os.path.join(OUT, 'cache')
README_BEGIN = '<!-- demo results: begin (written by scripts/demo.py --update-readme) -->'
README_END = '<!-- demo results: end -->'

#: the default recording: the lab scene, default seed and noise (config/sim.yaml), 40 s at 30 Hz
#: (one loop of the camera's path: every object is seen)
DEFAULT_SECONDS = bags.DEMO_BAG[1]


def log(msg: str) -> None:
    print('[demo %s] %s' % (time.strftime('%H:%M:%S'), msg), flush=True)


# ---------------------------------------------------------------------------------- inputs

def sim_bag(seconds: float, rate: float) -> tuple:
    """The cached lab bag and its ground-truth folder (recorded when missing or stale)."""
    log('simulator bag of the lab scene, %g s at %g Hz (recorded once into %s, then reused)'
        % (seconds, rate, os.path.relpath(CACHE, ROOT)))
    bag = bags.sim_bag(CACHE, 'lab', seconds, rate, quiet=False, timeout=1800)
    log('simulator bag %s' % os.path.relpath(bag, ROOT))
    return bag, bags.ground_truth_dir(bag)


def frames_bag(folder: str, max_frames: int) -> str:
    """The frame folder as a bag (cached by folder name and frame count)."""
    log('frames bag of %s (converted once into %s, then reused)'
        % (folder, os.path.relpath(CACHE, ROOT)))
    bag = bags.frames_bag(folder, CACHE, max_frames, quiet=False)
    log('frames bag %s' % os.path.relpath(bag, ROOT))
    return bag


# ------------------------------------------------------------------------------- the run

def describe(o) -> str:
    """One line about an ``Object`` message: ID, label, score, centroid and box (m), count."""
    c, s = o.centroid, o.box_size
    return ('#%-3d %-14s score %.2f  centroid (%6.2f, %6.2f, %5.2f) m  box %.2f x %.2f x %.2f m  '
            'seen %3d x%s' % (o.id, o.label, o.score, c.x, c.y, c.z, s.x, s.y, s.z,
                              o.n_detections, '' if o.confirmed else '  (unconfirmed)'))


def run_live(bag: str, launch_args: List[str], rate: float, map_dir: str, timeout: float,
             keep_logs: bool, query_center, query_label: str) -> int:
    """Master, pipeline, bag replay, save and query. Returns the number of confirmed objects."""
    if os.path.isdir(map_dir):      # the world node would load the previous run's map
        shutil.rmtree(map_dir)
    os.makedirs(map_dir)
    with RosSession(keep_logs=keep_logs) as ros:
        log('ROS master on %s (ROS_HOME %s)' % (ros.uri, ros.home))
        args = ['use_sim_time:=true', 'map_dir:=%s' % map_dir] + launch_args
        log('roslaunch semantic_mapping semantic_mapping.launch %s' % ' '.join(args))
        launch = ros.launch('semantic_mapping', 'semantic_mapping.launch', args)
        try:
            ros.wait_for_nodes(['/detection', '/mapping', '/world'], timeout=90)
            ros.wait_for_services(['/world/save_map', '/world/query_objects'], timeout=60)
        except TimeoutError as exc:
            print(open(ros.log_path('roslaunch'), errors='replace').read()[-4000:])
            raise RuntimeError('the pipeline did not come up: %s' % exc)
        ros.init_node('demo_navigator')       # what navigation code does: service proxies
        import rospy
        nav = WorldClient(timeout=30.0)
        try:
            time.sleep(2.0)  # subscriptions connect
            log('rosbag play --clock -r %g %s' % (rate, os.path.relpath(bag, ROOT)))
            t0 = time.monotonic()
            play = ros.popen(['rosbag', 'play', '--clock', '-q', '-r', str(rate), bag],
                             log_name='rosbag_play')
            try:
                play.wait(timeout)
            except subprocess.TimeoutExpired:
                raise RuntimeError('rosbag play did not finish within %.0f s' % timeout)
            if play.returncode != 0:
                raise RuntimeError('rosbag play exited with %d; see %s'
                                   % (play.returncode, ros.log_path('rosbag_play')))
            log('bag played in %.1f s; waiting for the pipeline to finish' % (time.monotonic() - t0))
            n = nav.wait_settled(timeout=60.0, quiet=4.0)
            log('%d objects in the map' % n)
            ans = nav.save('')
            log('/world/save_map -> success=%s: %s' % (ans.success, ans.message))
            if not ans.success:
                raise RuntimeError('save_map failed: %s' % ans.message)
            if query_center is None:      # the middle of what was mapped
                mapped = nav.get_all(confirmed_only=True)
                query_center = tuple(round(sum(getattr(o.centroid, k) for o in mapped)
                                           / max(len(mapped), 1), 1) for k in 'xyz')
            print('\n$ rosservice call /world/query_objects "{center: {x: %.1f, y: %.1f, z: %.1f}, '
                  'radius: 2.0, label: \'%s\', confirmed_only: true, include_clouds: false}"'
                  % (tuple(query_center) + (query_label,)))
            found = nav.query(query_center, 2.0, query_label, confirmed_only=True).objects
            print('%d %s within 2 m of (%.1f, %.1f, %.1f), nearest first:'
                  % (len(found), query_label or 'objects', *query_center))
            for o in found:
                print('  ' + describe(o))
            confirmed = nav.get_all(confirmed_only=True)
            print('\nthe whole map (confirmed objects, /world/get_all_objects):')
            for o in confirmed:
                print('  ' + describe(o))
            print()
        finally:
            rospy.signal_shutdown('demo finished')
        if launch.poll() is not None:
            raise RuntimeError('roslaunch exited early with %s' % launch.returncode)
    log('every process of the session has ended')
    return len(confirmed)


# ------------------------------------------------------------------------------- results

def evaluate(map_dir: str, gt_dir: str, report_dir: str) -> dict:
    from semantic_mapping.eval.evaluate import EvalConfig, evaluate_files
    from semantic_mapping.eval.report import format_table, write_report
    res = evaluate_files(map_dir, os.path.join(gt_dir, 'labels.json'),
                         os.path.join(gt_dir, 'scene.ply'), EvalConfig())
    print(format_table(res))
    written = write_report(res, report_dir)
    focus = res.at(0.4)
    print('\nat tau = 0.4: mAP %.3f, mLP %.3f (acceptance: mAP >= 0.85, mLP >= 0.70)'
          % (focus.mAP, focus.mLP))
    print('report and plots:')
    for name in sorted(written):
        print('  %-10s %s' % (name, os.path.relpath(written[name], ROOT)))
    return {'mAP': focus.mAP, 'mLP': focus.mLP, 'report': written['markdown'],
            'map_3d': written['map_3d']}


def camera_up(bag: str) -> "np.ndarray":
    """The world direction the camera's "up" (-y of the optical frame) points to on average over
    the bag's /tf: the vertical of a hand-held or robot-mounted recording whose world frame is
    not z-up (7-Scenes, TUM)."""
    import numpy as np
    import rosbag
    from semantic_mapping.ros.conversions import transform_to_matrix
    ups = []
    with rosbag.Bag(bag) as b:
        for _, msg, _ in b.read_messages(topics=['/tf']):
            for t in msg.transforms:
                ups.append(-transform_to_matrix(t.transform)[:3, 1])
    up = np.mean(ups, axis=0) if ups else np.array([0.0, 0.0, 1.0])
    return up / np.linalg.norm(up)


def compare_maps(live_dir: str, offline_dir: str, tolerance: float = 0.3) -> str:
    """Markdown: the live and the offline map side by side. Objects correspond when they have
    the same label and their centroids are within ``tolerance`` metres (nearest first, one to
    one); for each pair the centroid distance and the 3D Dice of the clouds (5 cm cells)."""
    import numpy as np
    from semantic_mapping import occupancy
    from semantic_mapping.world import load_map
    live, off = load_map(live_dir), load_map(offline_dir)
    pairs = sorted((float(np.linalg.norm(a.centroid - b.centroid)), i, j)
                   for i, a in enumerate(live) for j, b in enumerate(off) if a.label == b.label)
    used_a, used_b, matched = set(), set(), []
    for d, i, j in pairs:
        if d <= tolerance and i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            matched.append((live[i], off[j], d,
                            occupancy.dice(live[i].points, off[j].points, 0.05)))
    lines = ['| | live | offline |', '|---|---:|---:|',
             '| objects | %d | %d |' % (len(live), len(off)),
             '| confirmed | %d | %d |' % (sum(o.confirmed for o in live),
                                           sum(o.confirmed for o in off)),
             '| observations merged (sum of n_detections) | %d | %d |'
             % (sum(o.n_detections for o in live), sum(o.n_detections for o in off)),
             '', '- %d objects correspond (same label, centroids within %.2f m); centroid distance '
             'median %.3f m, max %.3f m; Dice of the clouds median %.2f, min %.2f.'
             % (len(matched), tolerance,
                float(np.median([m[2] for m in matched])) if matched else float('nan'),
                max([m[2] for m in matched], default=float('nan')),
                float(np.median([m[3] for m in matched])) if matched else float('nan'),
                min([m[3] for m in matched], default=float('nan')))]
    only_live = [o for i, o in enumerate(live) if i not in used_a]
    only_off = [o for j, o in enumerate(off) if j not in used_b]
    for name, objs in (('only in the live map', only_live), ('only in the offline map', only_off)):
        lines.append('- %s: %s' % (name, ', '.join('%s #%d at (%.2f, %.2f), %d points'
                                                   % (o.label, o.id, o.centroid[0], o.centroid[1],
                                                      len(o.points)) for o in objs) or 'none'))
    return '\n'.join(lines) + '\n'


def run_offline(bag: str, out_dir: str, preset: str = 'exact') -> None:
    """tools/offline_mapper on the same bag with the ground-truth detector and its ``preset``
    (``exact`` masks, or ``realistic``: masks and scores that fail as a real detector's do)."""
    log('offline_mapper on the same bag (every frame, no master), ground-truth preset %s' % preset)
    bags.run_tool('offline_mapper', ['--bag', bag, '--out', out_dir, '--detector', 'ground_truth',
                                     '--preset', preset], timeout=1800, quiet=False)


def update_readme(report_md: str, intro: str, appendix: str, map_3d: str) -> None:
    """Replace the README's generated results section (between the markers) with ``intro``,
    the evaluation report without its plots, and ``appendix``; and the README's picture of the
    map, ``docs/map3d_sim.png``, with ``map_3d`` (a report's PNG: the offline map's with
    ``--compare-offline``, which is the same every run, else the live map's)."""
    body = open(report_md, encoding='utf-8').read()
    body = re.sub(r'^# .*\n', '', body, count=1)
    body = body.split('\n## Plots', 1)[0].replace('\n## ', '\n#### ')
    body = body.replace(ROOT + os.sep, '')
    parts = [intro.strip(), body.strip(), appendix.strip(),
             'Plots: `demo_output/report/*.png` after `make demo`.']
    block = '%s\n%s\n%s' % (README_BEGIN, '\n\n'.join(p for p in parts if p), README_END)
    if update_section(os.path.join(ROOT, 'README.md'), README_BEGIN, README_END, block):
        log('README.md results section updated')
    else:
        log('README.md has no demo results markers (or they hold this already); not updated')
    log('README picture %s' % os.path.relpath(docs_picture(map_3d, 'map3d_sim.png'), ROOT))


# ---------------------------------------------------------------------------------- main

def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument('--model', help='YOLOv8-seg ONNX model: run the real detector on --frames')
    ap.add_argument('--frames', help='folder of real RGB-D frames (7-Scenes or TUM layout)')
    ap.add_argument('--max-frames', type=int, default=300, help='frames of --frames to use')
    ap.add_argument('--seconds', type=float, default=DEFAULT_SECONDS,
                    help='length of the simulator recording')
    ap.add_argument('--sim-rate', type=float, default=30.0, help='simulator frame rate (Hz)')
    ap.add_argument('--rate', type=float, default=0.0,
                    help='rosbag play rate (0 = 0.5 for the simulator, 0.1 for --model)')
    ap.add_argument('--keep-logs', action='store_true', help='keep ROS_HOME and the node logs')
    ap.add_argument('--compare-offline', action='store_true',
                    help='also map the bag with tools/offline_mapper and compare the two maps')
    ap.add_argument('--update-readme', action='store_true',
                    help="write the evaluation into README.md's demo results section")
    args = ap.parse_args(argv)
    if bool(args.model) != bool(args.frames):
        ap.error('--model and --frames go together')
    t_start = time.monotonic()
    map_dir = os.path.join(OUT, 'map')
    report_dir = os.path.join(OUT, 'report')
    os.makedirs(report_dir, exist_ok=True)
    try:
        if args.model:
            model = os.path.abspath(args.model)
            if not os.path.isfile(model):
                ap.error('model not found: %s' % model)
            bag = frames_bag(os.path.abspath(args.frames), args.max_frames)
            rate = args.rate or 0.1
            launch = ['backend:=onnx', 'model_path:=%s' % model]
            n = run_live(bag, launch, rate, map_dir, timeout=540, keep_logs=args.keep_logs,
                         query_center=None, query_label='chair')
            from semantic_mapping.eval.plots import plot_map_topdown
            from semantic_mapping.world import load_map
            path = plot_map_topdown(load_map(map_dir), os.path.join(report_dir, 'topdown.png'),
                                    'Map of %s (YOLOv8-seg), seen from above' % os.path.basename(
                                        os.path.normpath(args.frames)), up=camera_up(bag))
            log('%d confirmed objects; top-down picture: %s' % (n, os.path.relpath(path, ROOT)))
        else:
            bag, gt_dir = sim_bag(args.seconds, args.sim_rate)
            rate = args.rate or 0.5
            n = run_live(bag, ['backend:=ground_truth'], rate, map_dir, timeout=540,
                         keep_logs=args.keep_logs, query_center=(0.0, 0.0, 0.0),
                         query_label='chair')
            log('evaluating %s against %s' % (os.path.relpath(map_dir, ROOT),
                                              os.path.relpath(gt_dir, ROOT)))
            summary = evaluate(map_dir, gt_dir, report_dir)
            extra = ''
            picture = summary['map_3d']
            if args.compare_offline:
                off_dir = os.path.join(OUT, 'offline_map')
                run_offline(bag, off_dir)
                print('\n== offline map')
                off = evaluate(off_dir, gt_dir, os.path.join(OUT, 'offline_report'))
                picture = off['map_3d']     # the same bag, the same map every run
                table = compare_maps(map_dir, off_dir)
                extra = ('\n#### Live pipeline vs offline_mapper on the same bag\n\n%s\n'
                         'offline map at tau = 0.4: mAP %.3f, mLP %.3f (live: %.3f, %.3f)\n'
                         % (table, off['mAP'], off['mLP'], summary['mAP'], summary['mLP']))
                print(extra)
                with open(os.path.join(report_dir, 'live_vs_offline.md'), 'w') as f:
                    f.write(extra)
            # the simulator is kinder than real data (exact masks): the same bag again with the
            # realistic preset (coarse masks covering background, misregistration, real scores)
            real_dir = os.path.join(OUT, 'offline_map_realistic')
            run_offline(bag, real_dir, preset='realistic')
            print('\n== offline map, realistic ground-truth preset')
            realistic = evaluate(real_dir, gt_dir, os.path.join(OUT, 'realistic_report'))
            rpart = ('\n#### Realistic preset (offline_mapper --preset realistic)\n\n'
                     'Same bag, ground-truth detector with the `realistic` preset (masks at 1/8 '
                     'resolution with gaps closed, 1.5 px misregistration, scores and misses '
                     'calibrated on the real clip): at tau = 0.4 mAP %.3f, mLP %.3f (exact '
                     'masks, live: %.3f, %.3f).\n' % (realistic['mAP'], realistic['mLP'],
                                                      summary['mAP'], summary['mLP']))
            print(rpart)
            extra += rpart
            with open(os.path.join(report_dir, 'demo.json'), 'w') as f:
                json.dump({'bag': os.path.relpath(bag, ROOT), 'play_rate': rate,
                           'confirmed_objects': n, 'mAP@0.4': summary['mAP'],
                           'mLP@0.4': summary['mLP'], 'realistic_mAP@0.4': realistic['mAP'],
                           'realistic_mLP@0.4': realistic['mLP']}, f, indent=1)
            if args.update_readme:
                update_readme(summary['report'],
                              'Lab scene, %g s at %g Hz, noise `realsense`, ground-truth detector, '
                              'live pipeline (`rosbag play --clock -r %g`), %s.'
                              % (args.seconds, args.sim_rate, rate, time.strftime('%Y-%m-%d')),
                              extra, picture)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        print('demo FAILED: %s' % exc, file=sys.stderr)
        return 1
    log('demo finished in %.0f s; outputs in %s' % (time.monotonic() - t_start,
                                                     os.path.relpath(OUT, ROOT)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
