"""Two visits of the simulator's lab (issue #16): make_sim_bag's second visit (sim.revisit) and
offline_mapper continuing the first map with it (--load): removed objects leave, moved ones are
once at their new place, untouched ones keep their IDs; change detection off keeps everything."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from semantic_mapping.camera.config import CameraConfig
from semantic_mapping.camera.frames import SimSource
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.eval.revisit import check_maps, truth_of_scene
from semantic_mapping.mapping import MappingConfig
from semantic_mapping.ros.bag_writer import record_frames
from semantic_mapping.ros.offline import OfflineMapper
from semantic_mapping.sim.coco import INSTANCE_FACTOR
from semantic_mapping.sim.render import Renderer
from semantic_mapping.sim.revisit import RevisitConfig, ViewTimes, second_visit
from semantic_mapping.sim.scene import build_scene, obb_overlap
from semantic_mapping.sim.simulator import SimConfig, Simulator
from semantic_mapping.world import WorldConfig, load_map

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
SMALL = dict(width=320, height=240, fx=307.5, fy=307.5, cx=159.5, cy=119.5, rate=10.0)
SECONDS = 8.0
#: the rule over the short bags: 15 frames (1.5 s at 10 Hz) instead of 30 frames / 2 s at 30 Hz
RULE = dict(change_min_frames=15, change_min_seconds=1.0)


# ------------------------------------------------------------------------ the second visit

def test_second_visit_is_seeded_and_changes_what_it_says():
    scene = build_scene('lab', 0)
    a, ra = second_visit(scene, RevisitConfig(seed=3))
    b, rb = second_visit(scene, RevisitConfig(seed=3))
    assert ra.to_dict() == rb.to_dict()
    assert [o.index for o in a.objects] == [o.index for o in b.objects]
    _, rc = second_visit(scene, RevisitConfig(seed=4))
    assert rc.to_dict() != ra.to_dict()
    before = scene.by_index()
    after = a.by_index()
    assert len(ra.removed) == 2 and len(ra.moved) == 2 and ra.hidden
    assert not set(ra.removed) & set(after)
    for i, (dx, dy) in ra.moved.items():
        np.testing.assert_allclose(after[i].box.center[:2] - before[i].box.center[:2], (dx, dy))
        assert not obb_overlap(after[i].box, before[i].box)     # no overlap with the old place
    untouched = set(before) - set(ra.removed) - set(ra.moved)
    for i in untouched:
        np.testing.assert_array_equal(after[i].mesh.vertices, before[i].mesh.vertices)


def test_the_crate_hides_its_object_for_the_whole_visit():
    cfg = SimConfig(width=160, height=120, fx=153.75, fy=153.75, cx=79.5, cy=59.5, rate=1.0)
    sim = Simulator(cfg)
    scene, rev = second_visit(sim.scene, RevisitConfig(), ViewTimes(sim, sim.n_frames(40.0)))
    hidden = scene.by_index()[rev.hidden]
    value = hidden.instance_value
    seen_before = seen_after = 0
    before, after = Renderer(sim.scene, sim.intrinsics, 1), Renderer(scene, sim.intrinsics, 1)
    for i in range(sim.n_frames(40.0)):
        T = sim.trajectory.T_map_camera(sim.time_of(i))
        seen_before += int((before.render(T).instance == value).sum())
        seen_after += int((after.render(T).instance == value).sum())
    assert seen_before > 100 and seen_after == 0
    assert value >= INSTANCE_FACTOR


def test_too_few_candidates_is_a_clear_error():
    with pytest.raises(ValueError, match='can change'):
        second_visit(build_scene('lab', 0), RevisitConfig(remove=20))


# ------------------------------------------------------------------------ mapping both visits

@pytest.fixture(scope='module')
def visits(tmp_path_factory):
    """Both bags (8 s of the lab at 320x240, 10 Hz; the second an hour later with one object
    removed and one moved, chosen in view of its path), the first map, the scenes and the
    changes."""
    d = tmp_path_factory.mktemp('revisit')
    c1 = SimConfig(**SMALL)
    first = SimSource(CameraConfig(sim=c1), seconds=SECONDS)
    record_frames(first, str(d / 'v1.bag'), len(first))
    c2 = SimConfig(start_time=c1.start_time + 3600.0, **SMALL)
    sim2 = Simulator(c2)
    scene2, rev = second_visit(sim2.scene, RevisitConfig(remove=1, move=1, hide=False),
                               ViewTimes(sim2, sim2.n_frames(SECONDS)))
    second = SimSource(CameraConfig(sim=c2), seconds=SECONDS, scene=scene2)
    record_frames(second, str(d / 'v2.bag'), len(second))
    map1 = str(d / 'map1')
    mapper().run(str(d / 'v1.bag'), map1, progress=False)
    return d, map1, first.sim.scene, scene2, rev


def mapper(workers=0, **world):
    return OfflineMapper(DetectionConfig(backend='ground_truth'), MappingConfig(),
                         WorldConfig(**dict(RULE, **world)), workers=workers)


def test_second_visit_removes_the_gone_and_keeps_the_rest(visits):
    d, map1, scene1, scene2, rev = visits
    out = str(d / 'map2')
    m = mapper()
    res = m.run(str(d / 'v2.bag'), out, progress=False, load_dir=map1)
    assert res.loaded == len(load_map(map1))
    m1, m2 = load_map(map1), load_map(out)
    report = check_maps(m1, m2, truth_of_scene(scene1), truth_of_scene(scene2), rev.to_dict())
    assert report.ok, report.lines()
    removed = [i for ch in res.changes for i in ch['removed']]
    assert removed and not set(removed) & {o.id for o in m2}
    # IDs never repeat: the new objects come after the first map's next_id
    with open(os.path.join(map1, 'objects.json')) as f:
        next_id = json.load(f)['next_id']
    assert all(o.id >= next_id for o in m2 if o.id not in {p.id for p in m1})
    assert 'change detection at' in m.timing_summary(res)


def test_thesis_mode_keeps_every_confirmed_object(visits):
    d, map1, scene1, scene2, rev = visits
    out = str(d / 'map2_thesis')
    mapper(change_detection=False).run(str(d / 'v2.bag'), out, progress=False, load_dir=map1)
    kept = {o.id for o in load_map(out)}
    assert {o.id for o in load_map(map1) if o.confirmed} <= kept
    report = check_maps(load_map(map1), load_map(out), truth_of_scene(scene1),
                        truth_of_scene(scene2), rev.to_dict())
    assert report.removed_left or report.moved_wrong      # the changes are not seen


def test_pipelined_second_visit_gives_the_serial_map(visits):
    d, map1, _, _, _ = visits
    serial, piped = str(d / 'serial'), str(d / 'piped')
    a = mapper().run(str(d / 'v2.bag'), serial, progress=False, load_dir=map1)
    b = mapper(workers=2).run(str(d / 'v2.bag'), piped, progress=False, load_dir=map1)
    assert a.changes == b.changes and a.loaded == b.loaded
    for name in sorted(os.listdir(serial)):
        with open(os.path.join(serial, name), 'rb') as f, open(os.path.join(piped, name),
                                                               'rb') as g:
            assert f.read() == g.read(), name


def test_cli_load_of_a_missing_map_fails_cleanly(visits, tmp_path):
    d = visits[0]
    proc = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'offline_mapper'),
                           '--bag', str(d / 'v2.bag'), '--load', str(tmp_path / 'nothing'),
                           '--out', str(tmp_path / 'out'), '--detector', 'ground_truth',
                           '--no-progress'], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert 'no map at' in proc.stderr
    assert not os.path.exists(str(tmp_path / 'out'))
