#!/usr/bin/env python3
"""The annotation of the shared 7-Scenes redkitchen clip (frames 0-299), made reproducible.

    scripts/rosenv.sh python data/redkitchen/make_annotation.py --reference REF.ply \
        --out data/redkitchen/annotations.json --picture data/redkitchen/topdown.png

REF.ply is ``tools/reference_cloud`` of the bag ``make eval-real`` records (registered depth,
map frame z up, see README.md beside this file). What a person decided is the table
``OBJECTS`` below: for each object its COCO class and the region of the reference cloud it
occupies (an x/y rectangle in the map frame, a height band, and how the box's bottom and top
are set). Everything else is measured on the cloud: the points of the region (the largest
connected cluster, 3 cm neighbourhood, when asked), their footprint's minimal-area rectangle
(0.2nd-99.8th percentile along its axes, so a few stray points do not stretch it) and their height
range. The script prints each box and how many reference points it holds, writes the
labelCloud file and a top-down picture of the boxes over the cloud for a reviewer.
"""

import argparse
import json
import os
import sys
from typing import Dict, List

import cv2
import numpy as np
import open3d as o3d

from semantic_mapping.eval.labelcloud import LabelBox, points_in_box, write_labels

#: floor and table-top heights in the map frame, metres (RANSAC planes of the reference cloud:
#: the floor is the largest plane with a vertical normal, 22.9k points; the table top the
#: median height of the points over the table's middle)
FLOOR_Z = -1.530
TABLE_TOP_Z = -0.827

#: the room's walls run along this heading in the map frame, degrees (the back wall's RANSAC
#: plane normal is (-0.053, 0.998, -0.037))
WALL_YAW = 3.0

#: name, COCO class, x range, y range, z range (map frame, metres), cluster (keep the largest
#: 3 cm-connected cluster), bottom (None = lowest point; a number = that height, e.g. the floor
#: for furniture whose legs the depth camera saw only in part), yaw (degrees; None = the
#: footprint's minimal-area rectangle decides; the room's heading for objects whose outline
#: the camera's field of view cuts, where that rectangle would be skewed)
OBJECTS: List[Dict] = [
    # the table: two tables pushed together end to end (the seam at x ~ 0.33 m, the right one's
    # top ~1 cm higher), one dining table to a user; its top decides the footprint. The depth
    # camera saw its left ~1.6 m in frames 0-299 (the rest lies outside its field of view)
    dict(name='table', label='dining table', x=(-1.05, 0.75), y=(0.78, 2.05),
         z=(TABLE_TOP_Z - 0.03, TABLE_TOP_Z + 0.02), cluster=True, bottom=FLOOR_Z, yaw=WALL_YAW),
    # chairs: the one at the table's left end (seen whole), the one at the near side (back
    # and legs), the two at the far side (backs above the table top, seen from the front)
    dict(name='chair left', label='chair', x=(-1.45, -0.88), y=(1.28, 2.0),
         z=(FLOOR_Z + 0.03, FLOOR_Z + 0.95), cluster=True, bottom=FLOOR_Z),
    dict(name='chair near', label='chair', x=(-0.72, -0.08), y=(0.78, 1.02),
         z=(FLOOR_Z + 0.03, FLOOR_Z + 0.95), cluster=False, bottom=FLOOR_Z),
    dict(name='chair far left', label='chair', x=(-0.80, -0.20), y=(1.97, 2.40),
         z=(FLOOR_Z + 0.03, FLOOR_Z + 0.95), cluster=True, bottom=None),
    dict(name='chair far right', label='chair', x=(0.28, 0.62), y=(2.05, 2.40),
         z=(FLOOR_Z + 0.03, FLOOR_Z + 0.95), cluster=True, bottom=None),
    # the two mugs on the table
    dict(name='cup left', label='cup', x=(-0.86, -0.70), y=(1.71, 1.88),
         z=(TABLE_TOP_Z + 0.008, TABLE_TOP_Z + 0.12), cluster=True, bottom=TABLE_TOP_Z),
    dict(name='cup right', label='cup', x=(0.16, 0.30), y=(1.58, 1.76),
         z=(TABLE_TOP_Z + 0.008, TABLE_TOP_Z + 0.12), cluster=True, bottom=TABLE_TOP_Z),
    # magazines lying on the table (COCO 'book'): the purple one and the overlapping pile
    dict(name='magazine purple', label='book', x=(-0.40, -0.10), y=(1.28, 1.62),
         z=(TABLE_TOP_Z + 0.002, TABLE_TOP_Z + 0.02), cluster=True, bottom=TABLE_TOP_Z),
    dict(name='magazine pile', label='book', x=(-0.78, -0.42), y=(1.42, 1.80),
         z=(TABLE_TOP_Z + 0.002, TABLE_TOP_Z + 0.035), cluster=True, bottom=TABLE_TOP_Z),
    # the sink in the counter (the basin below the counter top) and the TV on the wall (the
    # depth camera saw only its lower left corner; the rest is outside its field of view)
    dict(name='sink', label='sink', x=(-1.10, -0.70), y=(2.90, 3.20),
         z=(-0.90, -0.675), cluster=True, bottom=None, yaw=WALL_YAW),
    dict(name='tv', label='tv', x=(-0.05, 0.45), y=(3.20, 3.50),
         z=(-0.08, 0.20), cluster=True, bottom=None, yaw=WALL_YAW),
]


def largest_cluster(points: np.ndarray, eps: float = 0.03) -> np.ndarray:
    """The largest eps-connected cluster of (N, 3) points (Open3D DBSCAN, 5 neighbours)."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    lab = np.asarray(pc.cluster_dbscan(eps=eps, min_points=5))
    if lab.size == 0 or lab.max() < 0:
        return points
    best = np.bincount(lab[lab >= 0]).argmax()
    return points[lab == best]


def fit_box(label: str, pts: np.ndarray, bottom, yaw_deg=None) -> LabelBox:
    """A z-up box around (N, 3) points: robust footprint (min-area or at ``yaw_deg``), heights."""
    if yaw_deg is None:
        yaw_deg = cv2.minAreaRect(pts[:, :2].astype(np.float32))[2]
    yaw = np.deg2rad(yaw_deg)
    axes = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    local = pts[:, :2] @ axes.T
    lo, hi = np.percentile(local, 0.2, axis=0), np.percentile(local, 99.8, axis=0)
    centre_xy = 0.5 * (lo + hi) @ axes
    z0 = float(pts[:, 2].min()) if bottom is None else float(bottom)
    z1 = float(pts[:, 2].max())
    R = np.eye(3)
    R[:2, 0], R[:2, 1] = axes[0], axes[1]
    dims = np.array([hi[0] - lo[0], hi[1] - lo[1], z1 - z0])
    if dims[1] > dims[0]:                     # length along the box's x, as labelCloud draws it
        R[:, [0, 1]] = R[:, [1, 0]]
        R[:, 1] = -R[:, 1]
        dims[[0, 1]] = dims[[1, 0]]
    return LabelBox(label, np.array([centre_xy[0], centre_xy[1], 0.5 * (z0 + z1)]), dims, R)


def annotate(points: np.ndarray) -> List[LabelBox]:
    """The boxes of ``OBJECTS`` fitted to the reference points ((N, 3) float64, map frame)."""
    boxes = []
    for spec in OBJECTS:
        (x0, x1), (y0, y1), (z0, z1) = spec['x'], spec['y'], spec['z']
        m = ((points[:, 0] > x0) & (points[:, 0] < x1) & (points[:, 1] > y0)
             & (points[:, 1] < y1) & (points[:, 2] > z0) & (points[:, 2] < z1))
        pts = points[m]
        if spec['cluster']:
            pts = largest_cluster(pts)
        if len(pts) < 20:
            raise SystemExit('%s: only %d reference points in its region; is REF the clip '
                             'made by make eval-real?' % (spec['name'], len(pts)))
        boxes.append(fit_box(spec['label'], pts, spec['bottom'], spec.get('yaw')))
    return boxes


def picture(points: np.ndarray, colours: np.ndarray, boxes: List[LabelBox], path: str,
            res: float = 0.01) -> None:
    """Top-down view (map x right, y up) of the cloud with the box footprints and names."""
    keep = points[:, 2] < 0.5
    P, C = points[keep], colours[keep]
    x0, y0 = np.floor(P[:, :2].min(axis=0) * 2) / 2
    W = int((P[:, 0].max() - x0) / res) + 2
    H = int((P[:, 1].max() - y0) / res) + 2
    img = np.zeros((H, W, 3), np.uint8)
    order = np.argsort(P[:, 2])                    # the highest point of a cell is drawn last
    iu = ((P[order, 0] - x0) / res).astype(int)
    iv = H - 1 - ((P[order, 1] - y0) / res).astype(int)
    img[iv, iu] = (C[order] * 255).astype(np.uint8)[:, ::-1]
    img = (img * 0.7).astype(np.uint8)
    scale = 2
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)

    def px(xy):
        return (int(((xy[0] - x0) / res) * scale), int((H - 1 - (xy[1] - y0) / res) * scale))

    for g in np.arange(x0, x0 + W * res, 0.5):
        cv2.line(img, px((g, y0)), px((g, y0 + H * res)), (90, 90, 90), 1)
        cv2.putText(img, '%.1f' % g, (px((g, 0))[0] + 2, 12), 0, 0.4, (200, 200, 200), 1)
    for g in np.arange(y0, y0 + H * res, 0.5):
        cv2.line(img, px((x0, g)), px((x0 + W * res, g)), (90, 90, 90), 1)
        cv2.putText(img, '%.1f' % g, (2, px((0, g))[1] - 3), 0, 0.4, (200, 200, 200), 1)
    for i, b in enumerate(boxes):
        v = b.vertices()[:4, :2]
        cv2.polylines(img, [np.array([px(p) for p in v], np.int32)], True, (0, 255, 255), 2)
        cv2.putText(img, '%d %s' % (i, b.label), px(b.centroid[:2] + [-0.05, 0.0]), 0, 0.45,
                    (0, 255, 0), 1)
    cv2.putText(img, 'redkitchen 0-299: reference cloud (top-down, map frame) and annotation',
                (8, img.shape[0] - 10), 0, 0.5, (255, 255, 255), 1)
    cv2.imwrite(path, img)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--reference', required=True)
    ap.add_argument('--out', required=True, help='labelCloud JSON to write')
    ap.add_argument('--picture', help='top-down PNG to write')
    args = ap.parse_args(argv)
    pc = o3d.io.read_point_cloud(args.reference)
    points, colours = np.asarray(pc.points), np.asarray(pc.colors)
    boxes = annotate(points)
    for spec, b in zip(OBJECTS, boxes):
        n = int(points_in_box(points, b).sum())
        print('%-16s %-12s centre %6.2f %6.2f %6.2f  size %.2f x %.2f x %.2f m  %6d points'
              % (spec['name'], b.label, *b.centroid, *b.dimensions, n))
    write_labels(args.out, boxes, pointcloud_path=os.path.basename(args.reference))
    with open(args.out, 'r', encoding='utf-8') as f:
        data = json.load(f)
    for spec, obj in zip(OBJECTS, data['objects']):
        obj['name'] = spec['label']
    with open(args.out, 'w', encoding='utf-8') as f:
        json.dump(data, f, indent=2)
        f.write('\n')
    if args.picture:
        picture(points, colours, boxes, args.picture)
    return 0


if __name__ == '__main__':
    sys.exit(main())
