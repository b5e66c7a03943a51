"""bench/report.py: results.json / results.md / plots / README table from a few synthetic
results files, with a failed script, a missing goal and a stale README block."""

import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from bench import report  # noqa: E402
from bench.common import record  # noqa: E402


def _write(out_dir, script, records):
    with open(os.path.join(out_dir, script + '.json'), 'w') as f:
        json.dump({'machine': {'cpu': 'Test CPU', 'cores': 2, 'python': '3.8'}, 'records': records}, f)


def _fixture(tmp_path):
    out = tmp_path / 'out'
    out.mkdir()
    world = []
    for stored, ms in ((10, 1.0), (100, 1.5), (1000, 2.5)):
        world.append(record('update per object, merge same side, %d stored' % stored, 'ms',
                            [ms, ms * 1.2, ms * 0.9], stored=stored))
    for n, ms in ((1, 3.0), (5, 9.0), (10, 14.0)):      # grows slower than the object count
        world.append(record('world update per frame, %d objects per frame, 1000 stored' % n, 'ms', [ms],
                            objects_per_frame=n, stored=1000))
    world.append(record('update per object, merge new side, 1000 stored', 'ms', [7.0], stored=1000))
    _write(str(out), 'bench_world', world)
    e2e = [record('offline lab, ground truth, ~3 objects per frame: frames/s', 'frames/s', [42.0]),
           record('live dropped frames, input 30 Hz', 'frames', [0], input_hz=30.0, play_rate=1.0),
           record('live dropped frames, input 60 Hz', 'frames', [12], input_hz=60.0, play_rate=2.0),
           record('live mapped rate, input 30 Hz', 'frames/s', [30.0], input_hz=30.0),
           record('live mapped rate, input 60 Hz', 'frames/s', [48.0], input_hz=60.0)]
    _write(str(out), 'bench_e2e', e2e)
    with open(str(out / report.STATUS_FILE), 'w') as f:
        json.dump({'bench_mapping': {'status': 'failed', 'rc': 1, 'seconds': 3.0,
                                     'error': 'Traceback ...\nValueError: boom'},
                   'bench_world': {'status': 'ok', 'seconds': 20.0}}, f)
    readme = tmp_path / 'README.md'
    readme.write_text('# x\n\n## Benchmarks\n\n%s\nold table\n%s\n\n- a typed line\n'
                      % (report.README_BEGIN, report.README_END))
    bench_dir = tmp_path / 'bench'
    bench_dir.mkdir()
    return out, bench_dir, readme


def test_report_from_synthetic_results(tmp_path):
    out, bench_dir, readme = _fixture(tmp_path)
    res = report.write_report(str(out), str(bench_dir), str(readme))

    with open(str(bench_dir / 'results.json')) as f:
        saved = json.load(f)
    assert saved == json.loads(json.dumps(res))
    assert saved['machine']['cpu'] == 'Test CPU'
    assert {r['script'] for r in saved['records']} == {'bench_world', 'bench_e2e'}
    for r in saved['records']:
        assert {'name', 'unit', 'median', 'p90', 'n', 'params'} <= set(r)
    assert saved['scripts']['bench_mapping']['status'] == 'failed'

    goals = {g['what']: g for g in saved['goals']}
    same = goals['World: update per object, 1000 stored (merge, same side)']
    assert same['met'] is True and same['median'] == 2.5
    assert goals['World: update per object, 1000 stored (merge, new face)']['met'] is False
    assert goals['Mapping: per frame at 5 objects']['median'] is None      # script failed
    assert goals['Offline mapper, ground-truth detector, ~3 objects per frame']['met'] is False
    live30 = [g for g in saved['goals'] if g['what'].startswith('Live pipeline at 30 Hz')][0]
    assert live30['met'] is True and live30['name'] == 'live dropped frames, input 30 Hz'
    sub = [g for g in saved['goals'] if g['goal'] == 'sub-linear']
    assert len(sub) == 1 and sub[0]['met'] is True and abs(sub[0]['median'] - 14.0 / 3.0) < 1e-9

    md = (bench_dir / 'results.md').read_text()
    assert '| update per object, merge same side, 1000 stored | 2.50 |' in md
    assert '`bench_mapping`: failed' in md and 'ValueError: boom' in md
    plots = sorted(os.listdir(str(bench_dir / 'plots')))
    assert plots == ['live_drops.png', 'live_rate.png', 'world_vs_objects_per_frame.png',
                     'world_vs_stored.png']               # no mapping records: no mapping plot
    for p in plots:
        with open(str(bench_dir / 'plots' / p), 'rb') as f:
            assert f.read(8) == b'\x89PNG\r\n\x1a\n'

    text = readme.read_text()
    assert 'old table' not in text and '- a typed line' in text
    assert text.count(report.README_END) == 1
    assert '| World: update per object, 1000 stored (merge, same side) | world 44 ms per object |' \
           ' ≤ 3 ms | 2.50 (2.90) ms | met |' in text
    assert 'Not run to the end: `bench_mapping` (failed)' in text
    report.write_report(str(out), str(bench_dir), str(readme))    # regenerating changes nothing
    assert readme.read_text() == text


def test_readme_block_goes_under_the_heading_when_no_markers(tmp_path):
    readme = tmp_path / 'README.md'
    readme.write_text('# x\n\n## Benchmarks\n\n- typed\n\n## Next\n')
    assert report.update_readme(str(readme), report.README_BEGIN + '\nT\n' + report.README_END)
    text = readme.read_text()
    assert text.index(report.README_BEGIN) < text.index('- typed') < text.index('## Next')
    assert not report.update_readme(str(readme), report.README_BEGIN + '\nT\n' + report.README_END)


def test_keep_takes_the_scripts_not_run_from_the_previous_results(tmp_path):
    out, bench_dir, readme = _fixture(tmp_path)
    report.write_report(str(out), str(bench_dir), None)       # every script's results
    for name in os.listdir(str(out)):                        # then only bench_model is run
        os.remove(str(out / name))
    _write(str(out), 'bench_model', [record('fp32 session.run, real clip', 'ms', [22.0]),
                                      record('session.run int8 / fp32, real clip', 'x', [4.0])])
    kept = report.write_report(str(out), str(bench_dir), str(readme), keep=True)
    assert '`bench_e2e`, `bench_mapping`, `bench_world` from the run before' in readme.read_text()
    assert {r['script'] for r in kept['records']} == {'bench_world', 'bench_e2e', 'bench_model'}
    assert kept['scripts']['bench_mapping']['status'] == 'failed'      # kept, as it was
    goals = {g['what']: g for g in kept['goals']}
    assert goals['World: update per object, 1000 stored (merge, same side)']['median'] == 2.5
    assert goals['Detection: session.run int8 / default model, real clip']['median'] == 4.0
    # a new run of bench_model replaces its old records, never adds to them
    _write(str(out), 'bench_model', [record('fp32 session.run, real clip', 'ms', [30.0])])
    again = report.write_report(str(out), str(bench_dir), None, keep=True)
    model = [r for r in again['records'] if r['script'] == 'bench_model']
    assert [r['median'] for r in model] == [30.0]
    plain = report.write_report(str(out), str(bench_dir), None)          # without keep
    assert {r['script'] for r in plain['records']} == {'bench_model'}


def test_growth_rows_call_a_cost_sub_linear_only_below_the_stored_ratio():
    records = [record('world growth 1000 -> 10000 stored: update per object, insert', 'x', [1.3],
                      linear=10.0),
               record('world growth 1000 -> 10000 stored: query radius 2 m, core', 'x', [12.0],
                      linear=10.0),
               record('world growth 1000 -> 10000 stored: get_all, core (the whole map)', 'x',
                      [10.5], linear=None),
               record('world growth 1000 -> 10000 stored: get_all per object, core', 'x',
                      [1.76], linear=1.0),
               record('update per object, insert, 1000 stored', 'ms', [0.3], stored=1000)]
    for r in records:
        r['script'] = 'bench_world'
    rows = {row['what']: row for row in report.growth_rows(records)}
    assert len(rows) == 4
    # a per-object share of a whole-map cost that grows is super-linear in all
    per_object = rows['World: growth 1000 -> 10000 stored: get_all per object, core']
    assert per_object['met'] is False and per_object['goal'] == 'sub-linear (< 1 x)'
    insert = rows['World: growth 1000 -> 10000 stored: update per object, insert']
    assert insert['met'] is True and insert['goal'] == 'sub-linear (< 10 x)'
    assert rows['World: growth 1000 -> 10000 stored: query radius 2 m, core']['met'] is False
    whole = rows['World: growth 1000 -> 10000 stored: get_all, core (the whole map)']
    assert whole['met'] is None and whole['goal'] == '-'


def test_bench_world_growth_records_divide_the_cpu_medians():
    from bench import bench_world
    records = [record('update per object, insert, %d stored (CPU time)' % n, 'ms', [ms], stored=n)
               for n, ms in ((100, 0.2), (1000, 0.3), (10000, 0.45))]
    records.append(record('world arrays per object, 1000 stored', 'kB', [35.0], stored=1000))
    records += [record('world arrays per object, 10000 stored', 'kB', [35.7], stored=10000),
                record('get_all, core, 1000 stored (CPU time)', 'ms', [4.0], stored=1000),
                record('get_all, core, 10000 stored (CPU time)', 'ms', [50.0], stored=10000)]
    bench_world.growth_records(records)
    growth = {r['name']: r for r in records if r['name'].startswith('world growth')}
    insert = growth['world growth 1000 -> 10000 stored: update per object, insert']
    assert abs(insert['median'] - 1.5) < 1e-12 and insert['params']['linear'] == 10.0
    arrays = growth['world growth 1000 -> 10000 stored: world arrays per object']
    assert abs(arrays['median'] - 1.02) < 1e-12 and arrays['params']['linear'] == 1.0
    whole = growth['world growth 1000 -> 10000 stored: get_all, core (the whole map)']
    assert whole['params']['linear'] is None and abs(whole['median'] - 12.5) < 1e-12
