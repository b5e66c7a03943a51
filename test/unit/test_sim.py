"""Simulator core: seeded scenes, non-intersection, exact depth, noise, trajectory, ground truth."""

import collections
import hashlib
import itertools

import numpy as np
import open3d as o3d
import pytest

from semantic_mapping.eval.labelcloud import points_in_box, read_labels
from semantic_mapping.sim import coco
from semantic_mapping.sim.ground_truth import GroundTruthAccumulator, backproject, write_ground_truth
from semantic_mapping.sim.noise import PRESETS, apply_depth_noise, make_noise
from semantic_mapping.sim.scene import build_building, build_scene, obb_overlap
from semantic_mapping.sim.simulator import SimConfig, Simulator
from semantic_mapping.sim.trajectory import Trajectory, TrajectoryParams

SMALL = dict(width=160, height=120, fx=154.0, fy=154.0, cx=79.5, cy=59.5)


@pytest.fixture(scope='module')
def lab():
    return build_scene('lab', 0)


@pytest.fixture(scope='module')
def warehouse():
    return build_scene('warehouse', 0)


def _scene_digest(scene):
    h = hashlib.sha256()
    for o in scene.objects:
        h.update(o.label.encode())
        for a in (o.mesh.vertices, o.mesh.triangles, o.mesh.colours, o.box.center, o.box.R, o.box.extent):
            h.update(np.ascontiguousarray(a).tobytes())
    h.update(scene.structure.vertices.tobytes())
    return h.hexdigest()


def test_same_seed_same_scene_bit_for_bit(lab):
    assert _scene_digest(build_scene('lab', 0)) == _scene_digest(lab)
    assert _scene_digest(build_scene('lab', 1)) != _scene_digest(lab)


def test_lab_content(lab):
    classes = collections.Counter(o.label for o in lab.objects)
    assert 25 <= len(lab.objects) <= 35
    assert len(classes) >= 8
    for name in ('chair', 'dining table', 'cup', 'bottle', 'laptop'):
        assert classes[name] >= 1, name
    # same-class objects close together: chairs around a table
    chairs = [o for o in lab.objects if o.label == 'chair']
    gaps = [np.linalg.norm(a.box.center[:2] - b.box.center[:2]) for a, b in itertools.combinations(chairs, 2)]
    assert min(gaps) < 0.8
    # small objects stand on tables
    on_tables = [o for o in lab.objects if o.support != 0]
    assert len(on_tables) >= 8
    tables = {o.index: o for o in lab.objects if o.label == 'dining table'}
    for o in on_tables:
        t = tables[o.support]
        assert abs(o.mesh.vertices[:, 2].min() - t.mesh.vertices[:, 2].max() - 0.002) < 1e-9


def test_warehouse_scale(warehouse):
    assert len(warehouse.objects) >= 150
    assert len({o.instance_value for o in warehouse.objects}) == len(warehouse.objects)


def test_building_is_seeded_holds_1000_objects_and_its_rooms_do_not_overlap():
    b = build_building()
    assert len(b.rooms) == 36 and b.n_objects >= 1000
    small, again = build_building((2, 2), seed=3), build_building((2, 2), seed=3)
    assert [_scene_digest(r) for r in small.rooms] == [_scene_digest(r) for r in again.rooms]
    assert _scene_digest(small.rooms[0]) != _scene_digest(build_building((2, 2), 4).rooms[0])
    assert len({r.seed for r in b.rooms}) == len(b.rooms)
    # every object of every room stays inside its own room's walls in the building frame
    spans = []
    for k, room in enumerate(small.rooms):
        hx, hy = room.half_size
        half = np.array([hx + 0.1, hy + 0.1])
        lo, hi = small.offsets[k, :2] - half, small.offsets[k, :2] + half
        for o in room.objects:
            v = (small.T_world_room(k)[:3, :3] @ o.mesh.vertices.T).T + small.offsets[k]
            assert (v[:, :2] > lo).all() and (v[:, :2] < hi).all()
        spans.append((lo, hi))
    for (alo, ahi), (blo, bhi) in itertools.combinations(spans, 2):
        assert (ahi <= blo).any() or (bhi <= alo).any()     # wall boxes apart on some axis
    with pytest.raises(ValueError):
        build_building((0, 3))


@pytest.mark.parametrize('name', ['lab', 'warehouse'])
def test_objects_never_intersect_and_boxes_enclose_meshes(name, lab, warehouse):
    scene = lab if name == 'lab' else warehouse
    for a, b in itertools.combinations(scene.objects, 2):
        if np.linalg.norm(a.box.center - b.box.center) > 0.5 * (np.linalg.norm(a.box.extent)
                                                               + np.linalg.norm(b.box.extent)):
            continue
        assert not obb_overlap(a.box, b.box), (a.label, a.index, b.label, b.index)
    for o in scene.objects:
        assert points_in_box(o.mesh.vertices, o.box, margin=1e-9).all(), o.label
        # inside the room
        assert (np.abs(o.mesh.vertices[:, :2]) < np.asarray(scene.half_size)).all()


def test_obb_overlap_detects_overlap(lab):
    a = lab.objects[0].box
    import dataclasses
    b = dataclasses.replace(a, center=a.center + np.array([0.5 * a.extent[0], 0, 0]))
    assert obb_overlap(a, b)
    c = dataclasses.replace(a, center=a.center + np.array([10.0, 0, 0]))
    assert not obb_overlap(a, c)


def test_instance_encoding(lab):
    o = lab.objects[3]
    assert o.instance_value == (o.class_id + 1) * 1000 + o.index
    cid, idx = coco.decode_instance(np.array([o.instance_value]))
    assert cid[0] == o.class_id and idx[0] == o.index
    assert coco.COCO_NAMES[o.class_id] == o.label


@pytest.fixture(scope='module')
def exact_sim(lab):
    return Simulator(SimConfig(noise='none', **SMALL), scene=lab)


def test_exact_depth_backprojects_onto_meshes_within_1mm(exact_sim, lab):
    rc = o3d.t.geometry.RaycastingScene()
    for m in [lab.structure] + [o.mesh for o in lab.objects]:
        t = o3d.t.geometry.TriangleMesh()
        t.vertex.positions = o3d.core.Tensor(m.vertices.astype(np.float32))
        t.triangle.indices = o3d.core.Tensor(m.triangles.astype(np.int32))
        rc.add_triangles(t)
    for i in (0, 200, 700):
        f = exact_sim.frame(i)
        z = f.depth.astype(np.float64) / 1000.0
        assert (z > 0).mean() > 0.95
        pts, _ = backproject(z, exact_sim.intrinsics)
        world = pts @ f.T_map_camera[:3, :3].T + f.T_map_camera[:3, 3]
        d = rc.compute_distance(o3d.core.Tensor(world.astype(np.float32))).numpy()
        assert d.max() < 1e-3, d.max()
        # every object pixel of the instance image is one of the scene's objects
        vals = set(np.unique(f.instance).tolist()) - {0}
        assert vals and vals <= {o.instance_value for o in lab.objects}


def _frame_digest(f):
    return hashlib.sha256(f.rgb.tobytes() + f.depth.tobytes() + f.instance.tobytes()).hexdigest()


def test_same_seed_same_frames_and_noise_is_seeded(lab):
    cfg = SimConfig(noise='realsense', **SMALL)
    a, b = Simulator(cfg, scene=lab), Simulator(cfg, scene=build_scene('lab', 0))
    assert _frame_digest(a.frame(42)) == _frame_digest(b.frame(42))
    assert _frame_digest(a.frame(42)) != _frame_digest(a.frame(43))
    other = Simulator(SimConfig(noise='realsense', seed=5, **SMALL))
    assert _frame_digest(other.frame(42)) != _frame_digest(a.frame(42))


def test_noise_effects():
    rng = np.random.default_rng(0)
    z = np.full((60, 80), 2.0, np.float32)
    z[:, 40:] = 4.0
    z[0, 0] = 0.0
    cos = np.ones_like(z)
    cos[10, :] = 0.05  # grazing
    none = apply_depth_noise(z, cos, PRESETS['none'], rng)
    np.testing.assert_array_equal(none, z)
    p = make_noise('realsense', {'dropout_prob': 0.0, 'max_range': 3.5})
    out = apply_depth_noise(z, cos, p, rng)
    assert (out[10] == 0).all()                         # grazing angle lost
    assert (out[:, 41:] == 0).all()                      # beyond max range
    assert out[0, 0] == 0.0
    core = out[20:50, 5:35]
    sigma = p.depth_sigma_const + p.depth_sigma_quad * 4.0
    assert abs(core.std() - sigma) < 0.3 * sigma          # noise grows with z^2
    edge = out[20:50, 39]
    assert ((edge > 2.05) & (edge < 3.95)).any()          # flying pixels between fg and bg
    with pytest.raises(ValueError):
        make_noise('realsense', {'no_such': 1.0})
    with pytest.raises(ValueError):
        make_noise('nope', {})


def test_trajectory_frames_and_drift():
    tr = Trajectory(TrajectoryParams(axes=(3.0, 2.0)))
    T = tr.T_map_camera(5.0)
    # optical z looks forward-ish and down (tilt), camera at its mounting height
    assert abs(T[2, 3] - 1.1) < 1e-9
    assert T[2, 2] < 0.0
    Tl = tr.T_link_optical()
    np.testing.assert_allclose(Tl[:3, 2], [1, 0, 0])   # optical z = link x
    np.testing.assert_allclose(Tl[:3, 0], [0, -1, 0])  # optical x = link -y
    np.testing.assert_allclose(tr.T_odom_base(7.0), tr.T_map_base(7.0))
    # base on its ellipse, moving
    p0, p1 = tr.T_map_base(0.0)[:3, 3], tr.T_map_base(1.0)[:3, 3]
    assert abs(np.linalg.norm(p1 - p0) - 0.4) < 0.05
    drift = Trajectory(TrajectoryParams(axes=(3.0, 2.0), drift_translation=0.01, drift_yaw_deg=0.1))
    e10 = np.linalg.norm(drift.T_odom_base(10.0)[:3, 3] - drift.T_map_base(10.0)[:3, 3])
    e30 = np.linalg.norm(drift.T_odom_base(30.0)[:3, 3] - drift.T_map_base(30.0)[:3, 3])
    assert 0.0 < e10 < e30


def test_ground_truth_boxes_enclose_object_points(tmp_path, exact_sim, lab):
    acc = GroundTruthAccumulator(lab, exact_sim.intrinsics, voxel=0.01, stride=1)
    poses = []
    for i in range(0, 1200, 60):
        f = exact_sim.frame(i)
        acc.add(f.exact, f.T_map_camera)
        poses.append((f.stamp, f.T_map_camera))
    paths = write_ground_truth(str(tmp_path), lab, acc, poses)
    labels = read_labels(paths['labels'])
    assert [b.label for b in labels.boxes] == [o.label for o in lab.objects]
    per_object = acc.object_points()
    assert len(per_object) >= 0.8 * len(lab.objects)
    for o, box in zip(lab.objects, labels.boxes):
        pts = per_object.get(o.index)
        if pts is None:
            continue
        assert points_in_box(pts, box, margin=1e-3).all(), o.label
    # floor points are not inside any box (objects stand 2 mm above their support)
    floor = acc.points[(acc.instances == 0) & (np.abs(acc.points[:, 2]) < 1e-3)]
    assert len(floor) > 1000
    for box in labels.boxes:
        assert not points_in_box(floor, box).any()
    pc = o3d.io.read_point_cloud(paths['scene_cloud'])
    assert len(pc.points) == len(acc.points)
    assert len(open(paths['trajectory']).read().splitlines()) == len(poses) + 1


def test_bad_config():
    with pytest.raises(ValueError):
        SimConfig(noise='foggy')
    with pytest.raises(ValueError):
        build_scene('moon')
