#!/usr/bin/env python3
"""Change detection on two visits of the simulator's lab (issue #16): map, revisit, check.

Steps, for each detector preset (``exact``, ``realistic`` masks of the ground-truth backend):

1. the first visit's map: ``--first-map PRESET=DIR`` (e.g. ``eval3.sh``'s maps), else
   ``offline_mapper`` over ``--first-bag``;
2. the second visit (``--second-bag``; recorded with ``make_sim_bag --second-visit`` when
   missing: 30 s at 15 Hz, two objects removed, two moved, one closed in by a crate) continued
   from it (``offline_mapper --load``), with change detection on and, for comparison, off
   (thesis mode);
3. :func:`semantic_mapping.eval.revisit.check_revisit`: no removed object left, each moved one
   once at its new place, untouched confirmed objects keep their IDs, no duplicates, the
   hidden object and those outside the second path kept.

Writes ``OUT/revisit.json`` and ``OUT/revisit_topdown.png`` (the exact preset, before / after);
``--update-readme`` rewrites the README's generated section and its picture
``docs/revisit_topdown.png``. Exit status: 0 every check passed with change detection on, 1 not.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Dict, List, Optional, Sequence

os.environ.setdefault('OMP_NUM_THREADS', '1')

ROOT = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'test'))      # the development tooling, test/support

from support import bags  # noqa: E402
from support.bags import ground_truth_dir, run_tool  # noqa: E402
from support.pictures import docs_picture  # noqa: E402
from support.readme import update_section  # noqa: E402

from semantic_mapping.config import load_config  # noqa: E402
from semantic_mapping.detection.config import DetectionConfig  # noqa: E402
from semantic_mapping.eval.plots import plot_revisit  # noqa: E402
from semantic_mapping.eval.revisit import check_revisit  # noqa: E402
from semantic_mapping.mapping import MappingConfig  # noqa: E402
from semantic_mapping.ros.offline import OfflineMapper, default_workers  # noqa: E402
from semantic_mapping.types import OrientedBox  # noqa: E402
from semantic_mapping.world import WorldConfig, load_map  # noqa: E402

CACHE = os.path.join(ROOT, 'demo_output', 'cache')
README_BEGIN = '<!-- revisit results: begin (written by scripts/eval_revisit.py --update-readme) -->'
README_END = '<!-- revisit results: end -->'
#: the second visit make_sim_bag records when --second-bag is missing
SECOND_VISIT = ['--scene', 'lab', '--seconds', '30', '--rate', '15', '--second-visit',
                '--noise-set', 'colour_sigma=0']


def log(msg: str) -> None:
    print('[eval-revisit %s] %s' % (time.strftime('%H:%M:%S'), msg), flush=True)


def run(config_dir: str, preset: str, bag: str, out: str, load: str = '',
        change_detection: bool = True):
    """``offline_mapper`` in this process: the ground-truth backend with ``preset``."""
    det = load_config(DetectionConfig, config_dir, 'detection',
                      {'backend': 'ground_truth', 'ground_truth': {'preset': preset}})
    mcfg = load_config(MappingConfig, config_dir, 'mapping')
    wcfg = load_config(WorldConfig, config_dir, 'world',
                       {'frame_id': mcfg.world_frame, 'change_detection': change_detection})
    mapper = OfflineMapper(det, mcfg, wcfg, workers=default_workers())
    return mapper.run(bag, out, progress=False, load_dir=load)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--first-bag', default='',
                    help="the first visit (make_sim_bag, lab; default: make demo's bag, "
                         "recorded into demo_output/cache when missing)")
    ap.add_argument('--second-bag', default=os.path.join(CACHE, 'lab_second_visit.bag'),
                    help='the second visit (recorded here with make_sim_bag --second-visit '
                         'when missing)')
    ap.add_argument('--first-map', action='append', default=[], metavar='PRESET=DIR',
                    help='a first-visit map already made with that preset')
    ap.add_argument('--presets', default='exact,realistic')
    ap.add_argument('--config-dir', default=os.path.join(ROOT, 'config'))
    ap.add_argument('--out', default=os.path.join(ROOT, 'demo_output', 'revisit'))
    ap.add_argument('--update-readme', action='store_true',
                    help="rewrite README.md's generated change-detection section")
    args = ap.parse_args(argv)
    given = dict(item.split('=', 1) for item in args.first_map)
    os.makedirs(args.out, exist_ok=True)
    if not args.first_bag:
        args.first_bag = bags.sim_bag(CACHE, *bags.DEMO_BAG, quiet=False, timeout=3600)
    if not os.path.exists(args.second_bag):
        log('recording the second visit %s' % args.second_bag)
        run_tool('make_sim_bag', SECOND_VISIT + ['--out', args.second_bag], timeout=3600)
    gt1, gt2 = ground_truth_dir(args.first_bag), ground_truth_dir(args.second_bag)
    with open(os.path.join(gt2, 'changes.json'), encoding='utf-8') as f:
        changes = json.load(f)
    results: Dict[str, Dict] = {}
    ok = True
    for preset in args.presets.split(','):
        first = given.get(preset) or os.path.join(args.out, preset, 'first')
        if preset not in given:
            log('%s: first visit' % preset)
            run(args.config_dir, preset, args.first_bag, first)
        entry: Dict = {'first_map': os.path.relpath(os.path.abspath(first), ROOT),
                       'first_objects': len(load_map(first))}
        for mode, on in (('change', True), ('thesis', False)):
            log('%s: second visit, change detection %s' % (preset, 'on' if on else 'off'))
            second = os.path.join(args.out, preset, 'second_' + mode)
            res = run(args.config_dir, preset, args.second_bag, second, first, on)
            rep = check_revisit(first, second, gt1, gt2)
            entry[mode] = {'objects': res.objects, 'ok': rep.ok, 'lines': rep.lines(),
                           'changes': res.changes, 'report': rep.__dict__}
            for line in rep.lines():
                log('  %s' % line)
        ok = ok and entry['change']['ok']
        results[preset] = entry
    with open(os.path.join(args.out, 'revisit.json'), 'w', encoding='utf-8') as f:
        json.dump({'changes': changes, 'results': results}, f, indent=1, default=list)
    picture = None
    if 'exact' in results:
        e = results['exact']
        removed = [i for ch in e['change']['changes'] for i in ch['removed']]
        crate = changes.get('crate')
        extra = [('new crate', OrientedBox(crate['center'], [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                                           crate['extent']))] if crate else []
        picture = plot_revisit(load_map(os.path.join(ROOT, e['first_map'])),
                               load_map(os.path.join(args.out, 'exact', 'second_change')),
                               os.path.join(args.out, 'revisit_topdown.png'),
                               'Lab, exact masks: first visit / second visit (2 removed, '
                               '2 moved, 1 closed in by a crate)', removed, extra)
        log('picture %s' % picture)
    if args.update_readme:
        block = '%s\n%s\n%s' % (README_BEGIN, readme_block(results, changes, args.first_bag,
                                                         args.second_bag), README_END)
        if update_section(os.path.join(ROOT, 'README.md'), README_BEGIN, README_END, block,
                          heading='#### Change detection results (generated)'):
            log('README.md change-detection section updated')
        if picture is not None:
            log('README picture %s' % os.path.relpath(
                docs_picture(picture, 'revisit_topdown.png'), ROOT))
    return 0 if ok else 1


def recording(bag: str) -> str:
    """'S s at R Hz' of a make_sim_bag recording (its ``.settings.json``), '' if unknown."""
    try:
        with open(bag + '.settings.json', encoding='utf-8') as f:
            settings = json.load(f)['settings']
        return '%g s at %g Hz' % (settings['seconds'], settings['sim']['rate'])
    except (OSError, ValueError, KeyError):
        return ''


def readme_block(results: Dict[str, Dict], changes: Dict, first: str, second: str) -> str:
    """The README section: the scenario, one row per preset and mode, the picture."""
    moved = ', '.join(sorted(changes['moved'], key=int))
    lines = ['First visit %s, second visit %s an hour later (`make_sim_bag --second-visit`): '
             'instances %s removed, %s moved, %s closed in by a crate, %s never in view on the '
             'second path; default configuration, %s.'
             % (recording(first), recording(second), changes['removed'], moved,
                changes['hidden'], changes.get('unseen', []), time.strftime('%Y-%m-%d')), '',
             '| preset | change detection | objects before → after | removed (map IDs) | '
             'removed objects left | moved not once at the new place | untouched lost | '
             'duplicates | hidden kept | outside the path kept | all checks |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for preset, e in results.items():
        for mode in ('change', 'thesis'):
            r = e[mode]['report']
            removed = ', '.join('%s #%d' % (label, i) for ch in e[mode]['changes']
                                for i, label in zip(ch['removed'], ch['labels'])) or '-'
            lines.append('| %s | %s | %d → %d | %s | %d | %d | %d | %d | %d/%d | %d/%d | %s |' % (
                preset, 'on' if mode == 'change' else 'off (thesis)', e['first_objects'],
                e[mode]['objects'], removed, len(r['removed_left']), len(r['moved_wrong']),
                len(r['lost']), len(r['duplicates']), len(r['kept_hidden']),
                len(r['hidden_ids']), len(r['kept_unseen']), len(r['unseen_ids']),
                'pass' if e[mode]['ok'] else '**fail**'))
    lines += ['', '![Before / after the second visit, top-down](docs/revisit_topdown.png)']
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
