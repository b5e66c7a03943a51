"""Two chairs side by side with a 0.25 m gap, in a seeded simulator scene, mapped through the
world model: they must stay two (issue 13, item 3).

Rendered frames with ground-truth masks dilated by 8 px (as a mask head at 1/8 resolution
makes them: each chair's mask covers some wall and floor around it) go through the mapping
stage's per-frame code and then the world model, once with the defaults and once with the
fusion safeguards switched off, which fuses the two chairs into one 2.4 m chair: the scene
exercises exactly what the safeguards prevent.
"""

import math

import numpy as np
import pytest

from semantic_mapping.detection.config import GroundTruthConfig
from semantic_mapping.detection.ground_truth import GroundTruthBackend
from semantic_mapping.detection.pipeline import DetectionPipeline
from semantic_mapping.mapping import MappingConfig
from semantic_mapping.mapping.pipeline import map_frame
from semantic_mapping.sim import scene as sim_scene
from semantic_mapping.sim.simulator import SimConfig, Simulator
from semantic_mapping.types import DetectionFrame
from semantic_mapping.world import WorldConfig, WorldModel

GAP = 0.25
#: the frames (at 10 Hz) in which the camera passes the two chairs
FRAMES = range(112, 146)


def two_chairs(seed: int = 0) -> sim_scene.Scene:
    """A 5 x 5 m room with two chairs facing the room's centre, GAP apart, by a wall."""
    rng = np.random.default_rng([seed, 0x5CE7E])
    half, path = (2.5, 2.5), (1.1, 0.8)
    b = sim_scene._Builder(rng, half, path, path_clearance=0.3)
    a = b.add(b._make('chair', 0.0, 1.6, 0.0, -math.pi / 2))
    mesh = sim_scene.BUILDERS['chair'](rng)                 # local frame: width along y
    width = float(np.ptp(mesh.vertices[:, 1]))
    dx = 0.5 * a.box.extent[1] + GAP + 0.5 * width
    b.add(b._make('chair', dx, 1.6, 0.0, -math.pi / 2, mesh=mesh))
    return sim_scene.Scene(name='two_chairs', seed=seed, objects=b.objects,
                           structure=sim_scene._structure(half, 2.6, rng), half_size=half,
                           wall_height=2.6, path_axes=path)


@pytest.fixture(scope='module')
def mapped():
    scene = two_chairs()
    sim = Simulator(SimConfig(rate=10.0, threads=1), scene)
    det = DetectionPipeline(GroundTruthBackend(GroundTruthConfig(mask_dilation_px=8)))
    safe = WorldModel(WorldConfig())
    loose = WorldModel(WorldConfig(keep_apart_coobserved=False, size_prior=False,
                                   fuse_requires_contact=False))
    for i in FRAMES:
        f = sim.frame(i)
        inst = det.process(f.rgb, f.instance)
        frame = DetectionFrame(f.stamp, 'camera', inst, f.depth, sim.intrinsics)
        objs = map_frame(frame, f.T_map_camera, MappingConfig()).objects
        for w in (safe, loose):
            w.update(objs, stamp=f.stamp)
    return scene, safe, loose


def test_the_scene_has_two_chairs_a_gap_apart(mapped):
    scene, _, _ = mapped
    a, b = scene.objects
    gap = abs(b.box.center[0] - a.box.center[0]) - 0.5 * (a.box.extent[1] + b.box.extent[1])
    assert gap == pytest.approx(GAP, abs=1e-6)


def test_two_chairs_stay_two(mapped):
    scene, safe, _ = mapped
    chairs = [o for o in safe.get_all(confirmed_only=True) if o.label == 'chair']
    assert len(chairs) == 2
    mid = 0.5 * (scene.objects[0].box.center[0] + scene.objects[1].box.center[0])
    xs = sorted(float(o.centroid[0]) for o in chairs)
    assert xs[0] < mid < xs[1]                              # one on each chair
    assert all(np.max(o.box.extent) <= 1.3 + 1e-6 for o in chairs)


def test_without_the_safeguards_they_become_one_chair_between_them(mapped):
    scene, _, loose = mapped
    chairs = [o for o in loose.get_all(confirmed_only=True) if o.label == 'chair']
    assert len(chairs) == 1
    assert np.max(chairs[0].box.extent) > 1.3
