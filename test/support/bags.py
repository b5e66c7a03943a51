"""Recordings for the demo, the stress runs, the benchmarks and the tests, made once with the
repository's ``tools/`` into a cache directory the caller names (``demo_output/cache``,
``stress/out/cache``, ``bench/out/cache``; all git-ignored) and reused afterwards.

- :func:`sim_bag`: the simulator (``tools/make_sim_bag`` with ``config/sim.yaml``); the tool
  itself reuses a bag recorded with the same settings and simulator code, and records it again
  when either changed.
- :func:`frames_bag`: a folder of RGB-D frames (``tools/frames_to_bag``), cached by folder name,
  frame count, the converter's arguments and its code.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
from typing import Mapping, Optional, Sequence

from support import ROOT

#: the code that decides what frames_to_bag writes (a change records the bag again)
CONVERTER_CODE = (('tools', 'frames_to_bag'),
                  ('src', 'semantic_mapping', 'camera', 'frames.py'),
                  ('src', 'semantic_mapping', 'camera', 'registration.py'),
                  ('src', 'semantic_mapping', 'camera', 'config.py'),
                  ('src', 'semantic_mapping', 'ros', 'bag_writer.py'))

#: ``make demo``'s recording, (scene, seconds, rate in Hz): the lab scene for one loop of the
#: camera's path at 30 Hz (``scripts/demo.py``'s defaults; ``make screenshot`` replays it too)
DEMO_BAG = ('lab', 40.0, 30.0)


def run_tool(name: str, args: Sequence[str], timeout: float, quiet: bool = True) -> None:
    """Run ``tools/<name> args...`` with this interpreter.

    Args:
        quiet: keep the tool's output off the terminal (it is shown when the tool fails).

    Raises:
        RuntimeError: the tool failed (its exit status, and the end of its output if quiet).
        subprocess.TimeoutExpired: it ran past ``timeout`` seconds.
    """
    cmd = [sys.executable, os.path.join(ROOT, 'tools', name)] + list(args)
    out = subprocess.PIPE if quiet else None
    p = subprocess.run(cmd, timeout=timeout, stdout=out, stderr=subprocess.STDOUT if quiet else None)
    if p.returncode != 0:
        tail = p.stdout.decode('utf-8', 'replace')[-3000:] if quiet else ''
        raise RuntimeError('%s exited with %d%s' % (' '.join(cmd), p.returncode,
                                                    ':\n' + tail if tail else ''))


def sim_bag(cache_dir: str, scene: str = 'lab', seconds: float = 40.0, rate: float = 30.0,
            speed: Optional[float] = None, gt_every: int = 5,
            noise_set: Optional[Mapping[str, float]] = None, quiet: bool = True,
            timeout: float = 900.0) -> str:
    """A simulator recording in ``cache_dir``: ``<scene>_<seconds>s_<rate>Hz[_v<speed>].bag``
    with its ground truth in :func:`ground_truth_dir` (recorded when missing or stale).

    Args:
        scene: built-in scene (``lab``, ``warehouse``); the rest of the simulator settings are
            ``config/sim.yaml``'s.
        seconds: length of the recording, s. rate: frame rate, Hz.
        speed: the base's speed along its path, m/s (None: sim.yaml's).
        gt_every: ground truth accumulated every N frames.
        noise_set: noise parameters overridden (``make_sim_bag --noise-set``), e.g.
            ``{'colour_sigma': 0}``: no colour noise, a bag ~2.5x smaller.
        quiet: keep the tool's progress off the terminal.
        timeout: seconds the recording may take.

    Returns:
        The bag's path.
    """
    os.makedirs(cache_dir, exist_ok=True)
    name = '%s_%gs_%gHz%s' % (scene, seconds, rate, '_v%g' % speed if speed else '')
    bag = os.path.join(cache_dir, name + '.bag')
    args = ['--config', os.path.join(ROOT, 'config', 'sim.yaml'), '--scene', scene,
            '--seconds', str(seconds), '--rate', str(rate), '--gt-every', str(gt_every),
            '--out', bag]
    if speed:
        args += ['--speed', str(speed)]
    for key, value in sorted((noise_set or {}).items()):
        args += ['--noise-set', '%s=%g' % (key, value)]
    run_tool('make_sim_bag', args, timeout, quiet)
    return bag


def ground_truth_dir(bag: str) -> str:
    """The ground-truth folder ``make_sim_bag`` writes beside a bag (labels.json, scene.ply)."""
    return os.path.splitext(bag)[0] + '_gt'


def frames_bag(folder: str, cache_dir: str, max_frames: int, quiet: bool = True,
               timeout: float = 1800.0, extra_args: Sequence[str] = ()) -> str:
    """A folder of RGB-D frames (7-Scenes or TUM layout) as a bag in ``cache_dir``, named by the
    folder, ``max_frames`` and a digest of ``extra_args`` (more ``frames_to_bag`` arguments, e.g.
    ``['--world-up', '0', '0', '1']``) and of the converter's code (so a bag converted by an
    older converter is not reused); converted once, under a temporary name first, so a
    conversion that stops leaves no bag behind."""
    name = re.sub(r'[^A-Za-z0-9_.-]', '_', os.path.basename(os.path.normpath(folder)))
    h = hashlib.sha256(json.dumps([list(extra_args)]).encode('utf-8'))
    for part in CONVERTER_CODE:
        with open(os.path.join(ROOT, *part), 'rb') as f:
            h.update(f.read())
    bag = os.path.join(cache_dir, '%s_%d_%s.bag' % (name, max_frames, h.hexdigest()[:10]))
    if os.path.exists(bag):
        return bag
    os.makedirs(cache_dir, exist_ok=True)
    run_tool('frames_to_bag', ['--in', folder, '--out', bag + '.part', '--max-frames',
                               str(max_frames)] + list(extra_args), timeout, quiet)
    os.replace(bag + '.part', bag)
    return bag
