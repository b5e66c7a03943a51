"""The 3D picture of a saved map (semantic_mapping.eval.render, tools/render_map): each class in
its RViz colour in both viewpoints, the reference cloud under it, the same bytes every time."""

import os
import subprocess
import sys

import numpy as np
from PIL import Image

from semantic_mapping.colours import class_colour
from semantic_mapping.eval.render import render_map_3d, scene_bounds
from semantic_mapping.types import OrientedBox
from semantic_mapping.world.model import MappedObject
from semantic_mapping.world.persistence import load_map, save_map

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TOOL = os.path.join(REPO, 'tools', 'render_map')


def block(label, oid, lo, hi, step=0.02):
    """An object filling the box [lo, hi] (metres) with a grid of points."""
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    pts = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3).astype(np.float32)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return MappedObject(id=oid, points=pts, centroid=pts.mean(axis=0).astype(np.float64),
                        box=OrientedBox((lo + hi) / 2, np.eye(3), hi - lo), votes={},
                        label=label, score=0.9, confirmed=True)


OBJECTS = [block('chair', 1, (0.0, 0.0, 0.0), (0.5, 0.5, 0.9)),
           block('tv', 2, (2.0, 1.0, 0.5), (2.8, 1.1, 1.0))]
# a floor under the objects, inside their extent (the picture's bounds stay the same)
FLOOR = np.stack(np.meshgrid(np.arange(0.0, 2.8, 0.01), np.arange(0.0, 1.1, 0.01), [0.0],
                             indexing='ij'), axis=-1).reshape(-1, 3)


def pixels(path, colour, tol=6):
    img = np.asarray(Image.open(path).convert('RGB')).astype(int)
    return (np.abs(img - np.asarray(colour, int)) <= tol).all(axis=-1)


def test_each_class_in_its_colour_in_both_views_over_the_reference(tmp_path):
    path = render_map_3d(OBJECTS, str(tmp_path / 'pic' / 'map.png'), FLOOR, title='t')
    assert Image.open(path).size == (1300, 600)
    for o in OBJECTS:
        mask = pixels(path, class_colour(o.label))
        half = mask.shape[1] // 2
        assert mask[:, :half].sum() > 200 and mask[:, half:].sum() > 200, o.label
    # the same map without the reference: what differs is the floor, in grey
    bare = render_map_3d(OBJECTS, str(tmp_path / 'bare.png'))
    a = np.asarray(Image.open(path).convert('RGB')).astype(int)
    b = np.asarray(Image.open(bare).convert('RGB')).astype(int)
    changed = (a != b).any(axis=-1)
    assert changed.sum() > 3000
    greyish = (a.max(axis=-1) - a.min(axis=-1) <= 12) & changed
    assert greyish.sum() > 0.8 * changed.sum()


def test_the_same_map_gives_the_same_bytes(tmp_path):
    a = render_map_3d(OBJECTS, str(tmp_path / 'a.png'), FLOOR)
    b = render_map_3d(list(OBJECTS), str(tmp_path / 'b.png'), FLOOR.copy())
    with open(a, 'rb') as fa, open(b, 'rb') as fb:
        assert fa.read() == fb.read()


def test_bounds_hold_the_map_and_ignore_stray_reference_points():
    stray = np.concatenate([FLOOR, [[50.0, 50.0, 50.0]]])
    lo, hi = scene_bounds(OBJECTS, stray, margin=0.0)
    assert np.all(lo <= [0.0, 0.0, 0.0]) and np.all(hi >= [2.8, 1.1, 1.0])
    assert np.all(hi < 10.0)
    assert np.array_equal(scene_bounds([]), [[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])


def test_tool_renders_a_saved_map(tmp_path):
    save_map(str(tmp_path / 'map'), OBJECTS, 'map', next_id=3)
    out = tmp_path / 'out.png'
    done = subprocess.run([sys.executable, TOOL, '--map', str(tmp_path / 'map'), '--out',
                           str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert pixels(str(out), class_colour('tv')).sum() > 200
    assert len(load_map(str(tmp_path / 'map'))) == 2
    done = subprocess.run([sys.executable, TOOL, '--map', str(tmp_path / 'nothing'), '--out',
                           str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and 'nothing' in done.stderr
