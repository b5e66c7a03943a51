"""A saved map in 3D, rendered offscreen into a PNG (thesis Figures 7.3-7.4): each object's cloud
in its class's colour (:func:`semantic_mapping.colours.class_colour`, the colours RViz shows),
its box edges, a ``label #id`` text above it, over the scene's reference cloud (grey) when one is
given, seen from two viewpoints side by side.

Drawn with matplotlib's 3D axes on the Agg canvas (no display, no OpenGL: the same picture on
any machine with the same matplotlib, so a regenerated picture changes only when the map does).
All points are world coordinates, metres, z up (REP 103).

Usage::

    from semantic_mapping.world import load_map
    render_map_3d(load_map('demo_output/map'), 'map3d.png', reference=ref_points)
"""

from __future__ import annotations

import os
from typing import Any, Optional, Sequence, Tuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from semantic_mapping.colours import class_colour
from semantic_mapping.eval.labelcloud import LabelBox

#: the two viewpoints, (elevation, azimuth) in degrees: from the front left, high, and from the
#: opposite corner, lower
VIEWS: Tuple[Tuple[float, float], ...] = ((50.0, -60.0), (25.0, 120.0))
#: most reference points drawn (an even subsample beyond; they are context, the map is on top)
MAX_REFERENCE_POINTS = 60000
#: most points drawn per object (an even subsample beyond)
MAX_OBJECT_POINTS = 4000
#: the 12 edges of a box as pairs of :meth:`LabelBox.vertices` indices (bottom 0-3, top 4-7)
BOX_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
             (0, 4), (1, 5), (2, 6), (3, 7))


def _subsample(points: np.ndarray, limit: int) -> np.ndarray:
    """Every k-th row of ``points`` ((N, 3)) so that at most ``limit`` remain (deterministic)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p[::int(np.ceil(p.shape[0] / limit))] if p.shape[0] > limit else p


def box_vertices(box: Any, label: str = '') -> np.ndarray:
    """(8, 3) float64 corners, metres, of an ``OrientedBox`` or a ``LabelBox`` (order of
    :meth:`LabelBox.vertices`: bottom face 0-3, top face 4-7)."""
    b = box if isinstance(box, LabelBox) else LabelBox.from_oriented_box(label, box)
    return b.vertices()


def scene_bounds(objects: Sequence[Any], reference: Optional[np.ndarray] = None,
                 margin: float = 0.2) -> np.ndarray:
    """(2, 3) float64 lower and upper corner, metres, of what the picture shows: every object's
    points and box, and the reference cloud's 1st-99th percentile (a few stray points do not
    shrink the map), grown by ``margin``; a unit cube at the origin when there is nothing."""
    parts = []
    for o in objects:
        parts.append(np.asarray(o.points, dtype=np.float64).reshape(-1, 3))
        if getattr(o, 'box', None) is not None:
            parts.append(box_vertices(o.box, str(o.label)))
    if reference is not None and len(reference):
        ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
        parts.append(np.percentile(ref, [1.0, 99.0], axis=0))
    pts = np.concatenate(parts) if parts else np.zeros((0, 3))
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not pts.shape[0]:
        return np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])
    return np.stack([pts.min(axis=0) - margin, pts.max(axis=0) + margin])


def _draw(ax, objects: Sequence[Any], reference: Optional[np.ndarray], bounds: np.ndarray,
          elev: float, azim: float, text_size: float) -> None:
    """One viewpoint on the 3D axes ``ax``."""
    lo, hi = bounds
    if reference is not None and len(reference):
        ref = _subsample(reference, MAX_REFERENCE_POINTS)
        ref = ref[((ref >= lo) & (ref <= hi)).all(axis=1)]
        ax.scatter(ref[:, 0], ref[:, 1], ref[:, 2], s=0.25, c='0.72', linewidths=0,
                   depthshade=False, rasterized=True)
    for o in objects:
        colour = class_colour(str(o.label)) / 255.0
        alpha = 1.0 if getattr(o, 'confirmed', True) else 0.4
        p = _subsample(o.points, MAX_OBJECT_POINTS)
        if p.shape[0]:
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=3.0, color=colour, alpha=alpha,
                       linewidths=0, depthshade=False, rasterized=True)
        box = getattr(o, 'box', None)
        if box is None:
            continue
        v = box_vertices(box, str(o.label))
        for a, b in BOX_EDGES:
            ax.plot(*zip(v[a], v[b]), color=colour, lw=0.9, alpha=alpha)
        top = v[:, 2].max()
        c = v.mean(axis=0)
        ax.text(c[0], c[1], top + 0.05, '%s #%d' % (o.label, o.id), fontsize=text_size,
                ha='center', va='bottom', color='k', zorder=10)
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_xlabel('x (m)', fontsize=7)
    ax.set_ylabel('y (m)', fontsize=7)
    ax.set_zlabel('z (m)', fontsize=7)
    ax.tick_params(labelsize=6)


def render_map_3d(objects: Sequence[Any], path: str, reference: Optional[np.ndarray] = None,
                  title: str = '', views: Sequence[Tuple[float, float]] = VIEWS,
                  width_in: float = 13.0, height_in: float = 6.0, dpi: int = 100,
                  text_size: float = 6.0) -> str:
    """Render a map from each of ``views`` side by side into the PNG ``path``.

    Args:
        objects: map objects with ``id``, ``label``, ``points`` ((N, 3) float, metres), ``box``
            (``OrientedBox``, ``LabelBox`` or None) and optionally ``confirmed`` (unconfirmed
            ones are drawn translucent): e.g. :func:`semantic_mapping.world.load_map`'s objects
            or an evaluation's :class:`~semantic_mapping.eval.evaluate.Prediction` list.
        path: the PNG to write (its directory is created).
        reference: (K, 3) float metres, the scene's reference cloud, drawn grey under the map;
            None = the map alone.
        title: the picture's title ('' = none).
        views: (elevation, azimuth) pairs, degrees, one panel each.
        width_in, height_in, dpi: the picture's size (inches) and resolution: a
            ``width_in * dpi`` by ``height_in * dpi`` pixel PNG.
        text_size: label font size, points.

    Returns:
        ``path``.
    """
    bounds = scene_bounds(objects, reference)
    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    FigureCanvasAgg(fig)
    for k, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1, projection='3d')
        _draw(ax, objects, reference, bounds, elev, azim, text_size)
    classes = sorted({str(o.label) for o in objects})
    if classes:
        fig.legend([Line2D([], [], marker='o', ls='', ms=5, color=class_colour(c) / 255.0)
                    for c in classes], classes, loc='lower center', ncol=min(len(classes), 8),
                   fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.08, top=0.93, wspace=0.0)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, metadata={'Software': None})
    return path
