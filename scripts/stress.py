#!/usr/bin/env python3
"""make stress: the long reliability runs of the live pipeline (issue 8), on a private master.

Parts (each with the real detection (ground-truth backend), mapping and world nodes started
with roslaunch, and a simulator bag recorded once into ``stress/out/cache/``):

- ``load``: the ``lab`` scene recorded at 30 Hz, looped with ``rosbag play --clock -l`` (30
  frames per second), while 4 client processes call query / get_all / remove / clean_up in a
  tight loop for 60 s. Checks: no failed call, no exception in any node log, no removed ID in
  an answer to a later call, the settled map consistent (IDs, confirmed flags, queries agree
  with the object list). Reports p50 / p99 / max latency per service.
- ``replay``: the large ``warehouse`` scene (185 objects; one loop of the camera's path, 48 s
  at 10 Hz, base speed 1 m/s) looped for 5 minutes while the world node's resident memory
  (psutil) is sampled every second. Checks: the RSS levels off after the first loop (growth
  between the first and the second half of the rest at most max(20 MiB, 5 %)), no exception
  in any node log. Reports the curve (``stress/out/rss.png``) and figures.
- ``fuzz``: the hypothesis fuzz tests of the core (``test/unit/test_fuzz_*.py``) with the
  ``stress`` profile: new random examples every run, each test's example count times
  ``--fuzz-scale``. Check: pytest passes (a failure prints hypothesis' minimal example and a
  ``@reproduce_failure`` blob).
- ``kills``: the world node, autosaving every 2 s, SIGKILLed right after an autosave and
  restarted, several times during one lab replay. Checks: each restart reloads every object of
  the saved map, no object confirmed before the autosave is missing from it, IDs created after
  a restart never repeat one already used.

Results: ``stress/out/stress.json`` and a summary on the terminal; exit status 1 when a check
failed. Every process started here ends with the run (also on Ctrl-C or an error).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback
import xmlrpc.client
from typing import Dict, List, Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'test'))      # the development tooling, test/support

from support import reliability  # noqa: E402
from support.reliability import Pipeline, RssSampler, fused_into, lost_objects  # noqa: E402
from support.session import RosSession  # noqa: E402
from support.world_client import WorldClient  # noqa: E402

OUT = os.path.join(ROOT, 'stress', 'out')


def log(msg: str) -> None:
    print('[stress %s] %s' % (time.strftime('%H:%M:%S'), msg), flush=True)


class Diagnostics:
    """The latest ``/diagnostics`` values of the world node (objects, memory kB, counters)."""

    def __init__(self):
        import rospy
        from diagnostic_msgs.msg import DiagnosticArray
        self.latest: Dict[str, str] = {}
        self.sub = rospy.Subscriber('/diagnostics', DiagnosticArray, self._on_msg, queue_size=20)

    def _on_msg(self, msg) -> None:
        for st in msg.status:
            if st.name == '/world':
                self.latest = {kv.key: kv.value for kv in st.values}

    def get(self, key: str, default: float = float('nan')) -> float:
        try:
            return float(self.latest[key])
        except (KeyError, ValueError):
            return default


class Stress:
    def __init__(self, ros: RosSession, args):
        self.ros, self.args = ros, args
        self.results: Dict[str, dict] = {}
        self.failures: List[str] = []
        self._log_seen: set = set()

    def check(self, part: str, ok: bool, what: str) -> None:
        self.results[part].setdefault('checks', []).append({'ok': bool(ok), 'check': what})
        log('%s %s: %s' % ('PASS' if ok else 'FAIL', part, what))
        if not ok:
            self.failures.append('%s: %s' % (part, what))

    def new_log_problems(self) -> List[str]:
        found = [p for p in reliability.log_problems(self.ros.env['ROS_LOG_DIR'])
                 if p not in self._log_seen]
        self._log_seen.update(found)
        return found

    # ----------------------------------------------------------------------------- fuzz
    def fuzz(self) -> None:
        import glob
        import subprocess
        res = self.results.setdefault('fuzz', {})
        files = sorted(glob.glob(os.path.join(ROOT, 'test', 'unit', 'test_fuzz_*.py')))
        env = dict(os.environ, HYPOTHESIS_PROFILE='stress', FUZZ_SCALE=str(self.args.fuzz_scale))
        proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider']
                              + files, cwd=ROOT, env=env)
        res.update(files=len(files), scale=self.args.fuzz_scale, returncode=proc.returncode)
        self.check('fuzz', proc.returncode == 0,
                   'the fuzz tests pass with the stress profile (x%d examples)'
                   % self.args.fuzz_scale)

    # ----------------------------------------------------------------------------- load
    def load(self) -> None:
        a = self.args
        res = self.results['load'] = {'clients': a.clients, 'seconds': a.load_seconds}
        bag = reliability.replay_bag('lab', 20.0, 30.0, gt_every=30)
        res['bag'] = os.path.relpath(bag, ROOT)
        pipe = Pipeline(self.ros)
        play = None
        diag = Diagnostics()
        try:
            pipe.start_all()
            client = WorldClient()
            play = reliability.play(self.ros, bag, 1.0, loop=True, log_name='load_play')
            deadline = time.monotonic() + 60.0
            while len(client.get_all()) < 5 and time.monotonic() < deadline:
                time.sleep(0.2)
            res['objects_at_start'] = len(client.get_all())
            log('load: %d clients x %.0f s while the lab bag streams at 30 Hz (%d objects)'
                % (a.clients, a.load_seconds, res['objects_at_start']))
            frames0, t_load = diag.get('frames'), time.monotonic()
            calls = reliability.run_clients(self.ros, a.clients, a.load_seconds,
                                            os.path.join(OUT, 'load_clients'))
            res['world_frames_per_s'] = round((diag.get('frames') - frames0)
                                              / (time.monotonic() - t_load), 1)
            self.ros.stop(play)
            play = None
            final = client.settled()
            table = reliability.latency_table(calls)
            removed = reliability.removed_ids(calls)
            problems = reliability.load_problems(calls)
            by_op = {op: sum(len(c.get('removed', [])) for r in calls for c in r['calls']
                             if c['op'] == op) for op in ('remove', 'clean_up')}
            res.update({'latency_ms': table, 'removed': len(removed), 'objects_at_end': len(final),
                        'removed_by': by_op})
            log('  removed: %d by remove, %d by clean_up; the world node mapped %s frames/s '
                'meanwhile (its /diagnostics)' % (by_op['remove'], by_op['clean_up'],
                                                  res['world_frames_per_s']))
            for op in sorted(table):
                t = table[op]
                log('  %-9s %6d calls  %d failed  p50 %7.1f ms  p99 %7.1f ms  max %7.1f ms'
                    % (op, t['calls'], t['failed'], t['p50_ms'], t['p99_ms'], t['max_ms']))
            failed = [p for p in problems if 'failed' in p]
            self.check('load', not failed and table['all']['calls'] >= 100 * a.clients,
                       '%d calls, %d failed%s' % (table['all']['calls'], len(failed),
                                                  (': ' + failed[0]) if failed else ''))
            back = [p for p in problems if 'failed' not in p]
            back += ['removed object %d in the final map' % i for i in removed if i in final]
            self.check('load', removed and not back, '%d objects removed, none came back%s'
                       % (len(removed), (': ' + back[0]) if back else ''))
            incons = reliability.consistency_problems(client, n_probes=50)
            self.check('load', final and not incons, 'settled map of %d objects consistent%s'
                       % (len(final), (': ' + incons[0]) if incons else ''))
        finally:
            if play is not None:
                self.ros.stop(play)
            pipe.stop_all()
            diag.sub.unregister()
        logs = self.new_log_problems()
        res['log_problems'] = logs
        self.check('load', not logs, 'no exception in the node logs%s'
                   % ((': ' + logs[0]) if logs else ''))

    # ---------------------------------------------------------------------------- replay
    def replay(self) -> None:
        a = self.args
        res = self.results['replay'] = {'seconds': a.replay_seconds}
        bag_seconds = 48.0
        bag = reliability.replay_bag('warehouse', bag_seconds, 10.0, speed=1.0, gt_every=20)
        res['bag'] = os.path.relpath(bag, ROOT)
        loop_s = bag_seconds / a.replay_rate
        pipe = Pipeline(self.ros)
        play = None
        diag = Diagnostics()
        try:
            pipe.start_all()
            client = WorldClient()
            samplers = {n: RssSampler(pipe.pid(n), 1.0) for n in ('/world', '/mapping', '/detection')}
            for s in samplers.values():
                s.start()
            log('replay: warehouse bag looped at -r %g for %.0f s (one loop: %.0f s)'
                % (a.replay_rate, a.replay_seconds, loop_s))
            t0 = time.monotonic()
            play = reliability.play(self.ros, bag, a.replay_rate, loop=True, log_name='replay_play')
            marks = []
            next_mark = 0.0
            while time.monotonic() - t0 < a.replay_seconds:
                if time.monotonic() - t0 >= next_mark:
                    objs = client.get_all()
                    marks.append({'t': round(time.monotonic() - t0, 1), 'objects': len(objs),
                                  'detections': sum(o.n_detections for o in objs),
                                  'world_rss_MiB': round(samplers['/world'].samples[-1][1], 1),
                                  'model_memory_kB': diag.get('memory kB'),
                                  'frames': diag.get('frames'), 'dropped': diag.get('dropped')})
                    log('  t=%4.0f s: %4d objects, world RSS %6.1f MiB, stored clouds %6.0f kB, '
                        'world frames %s (dropped %s)'
                        % (marks[-1]['t'], marks[-1]['objects'], marks[-1]['world_rss_MiB'],
                           marks[-1]['model_memory_kB'], marks[-1]['frames'],
                           marks[-1]['dropped']))
                    next_mark += a.mark_every
                time.sleep(0.5)
            for s in samplers.values():
                s.stop()
            self.ros.stop(play)
            play = None
            res['marks'] = marks
            res['rss_MiB'] = {n: [(round(t, 1), round(r, 2)) for t, r in s.samples]
                              for n, s in samplers.items()}
        finally:
            if play is not None:
                self.ros.stop(play)
            pipe.stop_all()
            diag.sub.unregister()
        world = samplers['/world'].samples
        play_offset = t0 - samplers['/world'].t0      # sample times count from the sampler's start
        res['play_started_s'] = round(play_offset, 1)
        after = [(t, r) for t, r in world if t - play_offset >= loop_s]
        half = len(after) // 2
        if half >= 5:
            first, second = [r for _, r in after[:half]], [r for _, r in after[half:]]
            growth = max(second) - max(first)
            limit = max(20.0, 0.05 * max(first))
            n = len(after)
            mt = sum(t for t, _ in after) / n
            mr = sum(r for _, r in after) / n
            slope = (sum((t - mt) * (r - mr) for t, r in after)
                     / max(sum((t - mt) ** 2 for t, _ in after), 1e-9)) * 60.0
            res.update({'rss_first_loop_end_MiB': after[0][1], 'rss_max_first_half_MiB': max(first),
                        'rss_max_second_half_MiB': max(second), 'rss_growth_MiB': growth,
                        'rss_slope_MiB_per_min': slope, 'rss_limit_MiB': limit,
                        'rss_start_MiB': world[0][1], 'rss_end_MiB': world[-1][1]})
            self.check('replay', growth <= limit,
                       'world RSS levels off after the first loop: %.1f MiB at its end, max %.1f '
                       'then %.1f MiB in the two halves of the rest (growth %.1f <= %.1f MiB; '
                       'slope %.2f MiB/min)' % (after[0][1], max(first), max(second), growth,
                                                limit, slope))
        else:
            self.check('replay', False, 'too few RSS samples after the first loop (%d)' % len(after))
        if len(marks) >= 2:
            self.check('replay', marks[-1]['detections'] > marks[0]['detections'],
                       'the map kept being updated (%d -> %d detections merged)'
                       % (marks[0]['detections'], marks[-1]['detections']))
        logs = self.new_log_problems()
        res['log_problems'] = logs
        self.check('replay', not logs, 'no exception in the node logs%s'
                   % ((': ' + logs[0]) if logs else ''))
        self.plot(res)

    def plot(self, res: dict) -> None:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(8, 4))
        for name, samples in res.get('rss_MiB', {}).items():
            if samples:
                ax.plot([t for t, _ in samples], [r for _, r in samples], label=name + ' RSS')
        marks = res.get('marks', [])
        if marks:
            ax2 = ax.twinx()
            ax2.plot([m['t'] for m in marks], [m['objects'] for m in marks], 'k--', lw=0.8,
                     label='objects in the map')
            ax2.set_ylabel('objects')
            ax2.legend(loc='lower right', fontsize=8)
        ax.set_xlabel('s since the replay started')
        ax.set_ylabel('MiB')
        ax.set_title('Resident memory during a %.0f s looped warehouse replay' % res['seconds'])
        ax.legend(loc='upper left', fontsize=8)
        path = os.path.join(OUT, 'rss.png')
        fig.savefig(path, dpi=110, bbox_inches='tight')
        plt.close(fig)
        res['plot'] = os.path.relpath(path, ROOT)

    # ----------------------------------------------------------------------------- kills
    def kills(self) -> None:
        a = self.args
        res = self.results['kills'] = {'cycles': a.kill_cycles}
        bag = reliability.replay_bag('lab', 30.0, 10.0)
        map_dir = os.path.join(self.ros.home, 'kill_maps')
        os.makedirs(map_dir, exist_ok=True)
        period = 2.0
        pipe = Pipeline(self.ros, ['map_dir:=%s' % map_dir, 'autosave_period:=%g' % period])
        play = None
        cycles = []
        used_ids: Dict[int, float] = {}    # every ID seen -> its first_seen
        try:
            pipe.start_all()
            client = WorldClient()
            play = reliability.play(self.ros, bag, 0.5, log_name='kills_play')
            for k in range(a.kill_cycles):
                time.sleep(3.0)
                before, _ = reliability.kill_world_after_autosave(pipe, client, map_dir, period)
                saved = reliability.saved_snapshot(map_dir)
                pipe.start('/world')
                pipe.wait_ready(nodes=['/world'])
                reloaded = client.snapshot()
                lost, fused = lost_objects(before, saved)
                # the bag streams on during the restart: an unconfirmed saved object may be
                # cleaned up at once, a confirmed one may be fused into another by a new view
                missing = sorted(i for i, o in saved.items() if o['confirmed'] and i not in reloaded
                                 and fused_into(o, reloaded) is None)
                cleaned = sorted(i for i, o in saved.items() if not o['confirmed']
                                 and i not in reloaded)
                reused = [i for i, o in reloaded.items() if i in used_ids
                          and o['first_seen'] > used_ids[i] + 1e-3]
                for i, o in list(before.items()) + list(reloaded.items()):
                    used_ids.setdefault(i, o['first_seen'])
                cycles.append({'confirmed_before': sum(o['confirmed'] for o in before.values()),
                               'saved': len(saved), 'reloaded': len(reloaded), 'lost': lost,
                               'fused_before_the_save': fused,
                               'missing_after_reload': missing,
                               'unconfirmed_cleaned_after_reload': cleaned, 'reused_ids': reused})
                log('  kill %d: %d confirmed before the autosave, %d saved, %d after the '
                    'restart; lost %s, fused into another before the save %s, confirmed not '
                    'reloaded %s, unconfirmed cleaned up %s, reused IDs %s'
                    % (k + 1, cycles[-1]['confirmed_before'], len(saved), len(reloaded), lost,
                       fused, missing, cleaned, reused))
                if play.poll() is not None:
                    break
            play.wait(120.0)
            final = client.settled()
            reused = [i for i, o in final.items() if i in used_ids
                      and o['first_seen'] > used_ids[i] + 1e-3]
        finally:
            if play is not None:
                self.ros.stop(play)
            pipe.stop_all()
        res['kills'] = cycles
        self.check('kills', len(cycles) >= 2 and not any(c['lost'] or c['missing_after_reload']
                                                         for c in cycles),
                   '%d SIGKILLs after an autosave: every confirmed object saved and reloaded'
                   % len(cycles))
        self.check('kills', not reused and not any(c['reused_ids'] for c in cycles),
                   'no ID reused after a restart (%d objects at the end)' % len(final))
        logs = [p for p in self.new_log_problems()]
        res['log_problems'] = logs
        self.check('kills', not logs, 'no exception in the node logs%s'
                   % ((': ' + logs[0]) if logs else ''))


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument('--parts', default='load,replay,kills,fuzz',
                    help='comma-separated parts to run')
    ap.add_argument('--fuzz-scale', type=int, default=10,
                    help='fuzz part: multiplies each fuzz test\'s CI example count')
    ap.add_argument('--clients', type=int, default=4, help='load clients')
    ap.add_argument('--load-seconds', type=float, default=60.0, help='load duration per client')
    ap.add_argument('--replay-seconds', type=float, default=300.0, help='warehouse replay length')
    ap.add_argument('--replay-rate', type=float, default=1.0, help='rosbag play -r of the replay')
    ap.add_argument('--mark-every', type=float, default=15.0,
                    help='seconds between map snapshots during the replay')
    ap.add_argument('--kill-cycles', type=int, default=3, help='world SIGKILLs in the kills part')
    ap.add_argument('--keep-logs', action='store_true', help='keep ROS_HOME and the node logs')
    args = ap.parse_args(argv)
    parts = [p.strip() for p in args.parts.split(',') if p.strip()]
    unknown = set(parts) - {'load', 'replay', 'kills', 'fuzz'}
    if unknown:
        ap.error('unknown parts: %s' % ', '.join(sorted(unknown)))
    os.makedirs(OUT, exist_ok=True)
    t_start = time.monotonic()
    with RosSession(keep_logs=args.keep_logs) as ros:
        xmlrpc.client.ServerProxy(ros.uri).setParam('/stress', '/use_sim_time', True)
        ros.init_node('stress')
        import rospy
        stress = Stress(ros, args)
        try:
            for part in parts:
                t0 = time.monotonic()
                log('== %s' % part)
                try:
                    getattr(stress, part)()
                except Exception as exc:  # noqa: BLE001 - a part that breaks is a failed check
                    stress.results.setdefault(part, {})
                    stress.check(part, False, 'the part stopped with %r' % exc)
                    traceback.print_exc()
                stress.results[part]['wall_s'] = round(time.monotonic() - t0, 1)
        finally:
            rospy.signal_shutdown('stress finished')
            if args.keep_logs:
                log('logs kept in %s' % ros.home)
    results = {'date': time.strftime('%Y-%m-%d %H:%M:%S'), 'wall_s': round(time.monotonic()
                                                                           - t_start, 1),
               'failures': stress.failures, 'parts': stress.results}
    path = os.path.join(OUT, 'stress.json')
    with open(path, 'w') as f:
        json.dump(results, f, indent=1)
    print('\n== summary (%s, %.0f s)' % (os.path.relpath(path, ROOT), results['wall_s']))
    for part, res in stress.results.items():
        for c in res.get('checks', []):
            print('  %s %-6s %s' % ('PASS' if c['ok'] else 'FAIL', part, c['check']))
    print('stress: %s' % ('OK' if not stress.failures else '%d check(s) FAILED'
                          % len(stress.failures)))
    return 0 if not stress.failures else 1


if __name__ == '__main__':
    sys.exit(main())
