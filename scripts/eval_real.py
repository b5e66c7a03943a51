#!/usr/bin/env python3
"""make eval-real: map the shared real clip with the real detector and score it.

The clip is described by ``data/redkitchen/clip.json`` (frames in ``../shared``, how
``frames_to_bag`` converts them, the annotation and the plain-sense rules of the acceptance).
Steps, each cached in ``demo_output/real/`` where its input did not change:

1. ``tools/frames_to_bag`` converts the 300 frames into a bag: depth registered to colour, map z-up;
2. ``tools/reference_cloud`` fuses the bag's depth into the reference cloud (TSDF);
3. ``tools/offline_mapper --detector onnx`` maps the bag with the shared YOLOv8n-seg model
   (``--detector ground_truth`` is impossible here: a real clip has no ground-truth masks);
4. the map is scored against ``annotations.json`` (thesis chapter 7, ``semantic_mapping.eval``)
   and checked in plain terms (``semantic_mapping.eval.sanity``: box lengths per class, one
   dining table, each chair once and in its place).

Prints the table, the checks and every map object; writes ``demo_output/real/report/`` (with
``map_3d.png``, the map in 3D over the reference cloud) and ``real.json``; ``--update-readme``
rewrites the README's generated real-data section and its picture, ``docs/map3d_real.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import List, Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'test'))      # the development tooling, test/support

from support import bags  # noqa: E402
from support.pictures import docs_picture  # noqa: E402
from support.readme import update_section  # noqa: E402

from semantic_mapping.eval.evaluate import EvalConfig, evaluate_files  # noqa: E402
from semantic_mapping.eval.labelcloud import read_labels  # noqa: E402
from semantic_mapping.eval.report import format_markdown, format_table, write_report  # noqa: E402
from semantic_mapping.eval.sanity import SanityRules, sanity_checks  # noqa: E402
from semantic_mapping.paths import SHARED_MODEL, shared_path  # noqa: E402

CLIP_DIR = os.path.join(ROOT, 'data', 'redkitchen')
OUT = os.path.join(ROOT, 'demo_output', 'real')
README_BEGIN = '<!-- real results: begin (written by scripts/eval_real.py --update-readme) -->'
README_END = '<!-- real results: end -->'


def log(msg: str) -> None:
    print('[eval-real %s] %s' % (time.strftime('%H:%M:%S'), msg), flush=True)


def object_table(predictions) -> List[str]:
    """Markdown rows: every map object with its box (longest side first) and centre."""
    rows = ['| id | class | confirmed | box (m) | centre x, y, z (m) | points |',
            '|---:|---|---|---|---|---:|']
    for p in sorted(predictions, key=lambda p: (p.label, p.id)):
        box = ' × '.join('%.2f' % s for s in sorted(p.box.extent, reverse=True)) if p.box else '-'
        c = p.box.center if p.box is not None else p.points.mean(axis=0)
        rows.append('| %d | %s | %s | %s | %.2f, %.2f, %.2f | %d |'
                    % (p.id, p.label, 'yes' if p.confirmed else 'no', box, c[0], c[1], c[2],
                       len(p.points)))
    return rows


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--model', default=shared_path(*SHARED_MODEL), help='YOLOv8-seg ONNX model')
    ap.add_argument('--config-dir', default=os.path.join(ROOT, 'config'),
                    help='the mapper configuration (detection.yaml, mapping.yaml, world.yaml)')
    ap.add_argument('--update-readme', action='store_true',
                    help="rewrite README.md's generated real-data section")
    args = ap.parse_args(argv)
    with open(os.path.join(CLIP_DIR, 'clip.json'), encoding='utf-8') as f:
        clip = json.load(f)
    folder = shared_path(*clip['shared_folder'])
    for need in (folder, args.model):
        if not os.path.exists(need):
            print('eval-real: %s is missing (shared data: set SEMANTIC_MAPPING_SHARED)' % need,
                  file=sys.stderr)
            return 2
    cache = os.path.join(OUT, 'cache')
    log('bag of %s (%d frames; converted once, then reused)' % (folder, clip['frames']))
    bag = bags.frames_bag(folder, cache, int(clip['frames']), quiet=False,
                          extra_args=clip['frames_to_bag'])
    reference = os.path.splitext(bag)[0] + '_reference.ply'
    if not os.path.exists(reference):
        log('reference cloud (TSDF fusion of the bag\'s depth, once)')
        bags.run_tool('reference_cloud', ['--bag', bag, '--out', reference + '.part.ply'], 1800,
                      quiet=False)
        os.replace(reference + '.part.ply', reference)
    map_dir = os.path.join(OUT, 'map')
    log('mapping %s with the ONNX detector (%s)' % (os.path.relpath(bag, ROOT), args.model))
    t0 = time.perf_counter()
    bags.run_tool('offline_mapper', ['--bag', bag, '--out', map_dir, '--detector', 'onnx',
                                     '--model', args.model, '--config-dir', args.config_dir,
                                     '--no-progress'], 3600, quiet=False)
    seconds = time.perf_counter() - t0
    annotations = os.path.join(CLIP_DIR, clip['annotations'])
    res = evaluate_files(map_dir, annotations, reference, EvalConfig())
    written = write_report(res, os.path.join(OUT, 'report'))
    checks = sanity_checks(res.predictions, read_labels(annotations).boxes,
                           SanityRules.from_dict(clip))
    focus = res.at(0.4)
    print(format_table(res))
    print('\nat tau = 0.4: mAP %.3f, mLP %.3f (acceptance: mAP >= 0.80, mLP >= 0.60)'
          % (focus.mAP, focus.mLP))
    print('\nplain-sense checks:')
    for c in checks:
        print('  [%s] %-18s %s' % ('ok' if c.ok else 'FAIL', c.name, c.detail))
    print('\nmap objects:')
    for row in object_table(res.predictions)[2:]:
        print('  ' + row)
    summary = {'mAP@0.4': focus.mAP, 'mLP@0.4': focus.mLP, 'seconds': seconds,
               'checks': [c.__dict__ for c in checks], 'bag': os.path.relpath(bag, ROOT),
               'report': os.path.relpath(written['markdown'], ROOT)}
    with open(os.path.join(OUT, 'real.json'), 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=2)
    log('report: %s' % os.path.relpath(written['markdown'], ROOT))
    if args.update_readme:
        body = format_markdown(res).split('\n## Plots', 1)[0]
        body = body.split('\n', 1)[1] if body.startswith('# ') else body
        body = body.replace('\n## ', '\n#### ').replace(ROOT + os.sep, '')
        intro = ('Shared real clip (7-Scenes redkitchen, frames 0-299), the default model (the '
                 'float32 export of the shared YOLOv8n-seg int8 model) on the CPU, offline mapper, '
                 'default configuration, %s; annotation `data/redkitchen/annotations.json`.'
                 % time.strftime('%Y-%m-%d'))
        checks_md = ['#### Plain-sense checks', '', '| check | | detail |', '|---|---|---|'] + [
            '| %s | %s | %s |' % (c.name, 'ok' if c.ok else '**fails**', c.detail) for c in checks]
        objects_md = ['#### Map objects', ''] + object_table(res.predictions)
        block = '%s\n%s\n%s' % (README_BEGIN, '\n\n'.join(
            [intro, body.strip(), '\n'.join(checks_md), '\n'.join(objects_md)]), README_END)
        if update_section(os.path.join(ROOT, 'README.md'), README_BEGIN, README_END, block,
                          heading='#### Real data results (generated)'):
            log('README.md real-data section updated')
        log('README picture %s' % os.path.relpath(
            docs_picture(written['map_3d'], 'map3d_real.png'), ROOT))
    return 0


if __name__ == '__main__':
    sys.exit(main())
