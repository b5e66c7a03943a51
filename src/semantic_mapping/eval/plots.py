"""PNG plots of an evaluation, and the top-down picture of any map (matplotlib's object API with
the Agg canvas; no pyplot, no display).

- ``map_vs_tau.png``: mAP and mLP against the Dice threshold (thesis Figure 7.1).
- ``prf_vs_tau.png``: macro precision, recall and F1 against the threshold (Figure 7.2).
- ``ap_per_class.png``: AP of each class at the focus threshold.
- ``topdown.png`` (:func:`plot_topdown`): the reference cloud from above with the map's object
  clouds, the annotated boxes (black; dotted grey: skipped, no reference points) and the map's
  boxes (green: true positive at the focus threshold, red: not).
- :func:`plot_revisit`: before / after top-down of a map continued by a second visit (change
  detection's removals in red, new objects in green).
- :func:`plot_map_topdown`: a saved map without ground truth (e.g. real data), each object's
  cloud and box outline in its class's colour, seen along any "up" direction.
- ``map_3d.png``: the map in 3D over the reference cloud from two viewpoints
  (:func:`semantic_mapping.eval.render.render_map_3d`, in the colours RViz shows).

Every top-down picture projects world points, metres, onto the plane normal to "up" with
:func:`topdown_basis`.
"""

from __future__ import annotations

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from semantic_mapping.eval.evaluate import EvalResult
from semantic_mapping.eval.labelcloud import LabelBox
from semantic_mapping.eval.render import render_map_3d

#: Most reference points drawn in the top-down picture (an even subsample beyond that).
MAX_REFERENCE_POINTS = 200000


def _figure(w: float = 6.4, h: float = 4.0) -> Figure:
    fig = Figure(figsize=(w, h), dpi=120)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path)
    return path


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def hull_2d(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise, (K, 2)) of 2-D points (monotone chain; tolerates
    degenerate input: returns the distinct points it has)."""
    pts = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 2), axis=0)
    if pts.shape[0] < 3:
        return pts

    def half(seq: Sequence[np.ndarray]) -> List[np.ndarray]:
        out: List[np.ndarray] = []
        for p in seq:
            while len(out) >= 2 and _cross(out[-1] - out[-2], p - out[-2]) <= 0:
                out.pop()
            out.append(p)
        return out

    lower = half(list(pts))
    upper = half(list(pts[::-1]))
    return np.array(lower[:-1] + upper[:-1])


def topdown_basis(up: Optional[Sequence[float]] = None) -> np.ndarray:
    """The picture's axes for a view looking down along ``-up``.

    Args:
        up: (3,) the world's vertical (need not be unit length); None = world +z.

    Returns:
        (3, 2) float64 with orthonormal columns (picture x, picture y), both normal to ``up``:
        ``points @ basis`` gives the picture coordinates, metres. For +z: world x and y.
    """
    e3 = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64).reshape(3)
    e3 = e3 / np.linalg.norm(e3)
    a = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = a - float(a @ e3) * e3
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(e3, e1)], axis=1)


def _footprint(box: object, label: str, basis: np.ndarray) -> np.ndarray:
    """Closed outline ((K+1, 2) float64, picture metres) of a box seen along ``basis``'s
    normal: the 2-D hull of its projected corners. ``box``: a LabelBox or an OrientedBox."""
    b = box if isinstance(box, LabelBox) else LabelBox.from_oriented_box(label, box)  # type: ignore[arg-type]
    h = hull_2d(b.vertices() @ basis)
    return np.vstack([h, h[:1]]) if h.shape[0] else h


def _class_colors(classes: Sequence[str]) -> Dict[str, tuple]:
    from matplotlib import colormaps
    cmap = colormaps['tab20']
    return {c: cmap(i % 20) for i, c in enumerate(classes)}


def _plot_vs_tau(res: EvalResult, series, ylabel: str, title: str, path: str) -> str:
    """One line per (attribute of ThresholdResult, marker style, legend label) against tau."""
    per = res.per_threshold
    taus = [r.tau for r in per]
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    for attr, style, label in series:
        ax.plot(taus, [getattr(r, attr) for r in per], style, label=label)
    ax.set_xlabel('Dice threshold tau')
    ax.set_ylabel(ylabel)
    ax.set_ylim(0.0, 1.02)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    return _save(fig, path)


def plot_map_vs_tau(res: EvalResult, path: str) -> str:
    """mAP and mLP against the Dice threshold (thesis Figure 7.1); returns ``path``."""
    return _plot_vs_tau(res, [('mAP', 'o-', 'mAP'), ('mLP', 's--', 'mLP')], 'score',
                        'mAP vs Dice threshold', path)


def plot_prf_vs_tau(res: EvalResult, path: str) -> str:
    """Macro precision, recall and F1 against the Dice threshold (Figure 7.2); returns
    ``path``."""
    return _plot_vs_tau(res, [('precision', 'o-', 'precision'), ('recall', 's-', 'recall'),
                              ('f1', '^-', 'F1')], 'macro average',
                        'Precision, recall, F1 vs Dice threshold', path)


def plot_ap_per_class(res: EvalResult, path: str) -> str:
    """AP of each class at the focus threshold, bars labelled TP/GT; returns ``path``."""
    tau = res.config.focus_tau
    focus = res.at(tau)
    classes = list(res.classes)
    aps = [focus.classes[c].ap for c in classes]
    fig = _figure(max(6.4, 0.45 * len(classes) + 2.0), 4.0)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(classes))
    bars = ax.bar(x, aps, color='tab:blue')
    for b, c in zip(bars, classes):
        k = focus.classes[c]
        ax.text(b.get_x() + b.get_width() / 2, b.get_height() + 0.01, '%d/%d' % (k.tp, k.n_gt),
                ha='center', va='bottom', fontsize=7)
    ax.set_xticks(x)
    ax.set_xticklabels(classes, rotation=45, ha='right')
    ax.set_ylim(0.0, 1.1)
    ax.set_ylabel('AP')
    ax.set_title('AP per class at tau = %.1f (mAP %.3f; labels: TP/GT)' % (tau, focus.mAP))
    ax.grid(True, axis='y', alpha=0.3)
    return _save(fig, path)


def _scatter(ax, points: np.ndarray, basis: np.ndarray, **style: Any) -> None:
    """Points ((N, 3) float, metres) projected with ``basis`` ((3, 2)), as small dots."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3) @ basis
    if p.shape[0]:
        ax.scatter(p[:, 0], p[:, 1], linewidths=0, rasterized=True, **style)


def _outline(ax, box: object, label: str, basis: np.ndarray, fmt: str, **style: Any) -> bool:
    """A box's projected outline; False (nothing drawn) for a degenerate one."""
    fp = _footprint(box, label, basis)
    if fp.shape[0]:
        ax.plot(fp[:, 0], fp[:, 1], fmt, **style)
    return bool(fp.shape[0])


def plot_topdown(res: EvalResult, reference: np.ndarray, path: str) -> str:
    """The evaluation's top-down picture (world +z up; see the module docstring): reference
    cloud ((N, 3) float, metres; subsampled to :data:`MAX_REFERENCE_POINTS`), the map's
    clouds, the annotated and the map's boxes. Returns ``path``."""
    tau = res.config.focus_tau
    focus = res.at(tau)
    preds = res.predictions
    colors = _class_colors(res.classes)
    basis = topdown_basis()
    fig = _figure(8.0, 8.0)
    ax = fig.add_subplot(1, 1, 1)
    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    if ref.shape[0] > MAX_REFERENCE_POINTS:
        ref = ref[::int(np.ceil(ref.shape[0] / MAX_REFERENCE_POINTS))]
    _scatter(ax, ref, basis, s=0.2, c='0.75')
    for p in preds:
        _scatter(ax, p.points, basis, s=2.0, color=colors.get(p.label, 'k'))
    for g in res.ground_truth:
        if _outline(ax, g.box, g.label, basis, '-', color='k', lw=1.0):
            c = np.asarray(g.box.centroid, dtype=np.float64) @ basis
            ax.text(c[0], c[1], g.label, fontsize=6, ha='center', va='center', color='k')
    for g in res.skipped_gt:
        _outline(ax, g.box, g.label, basis, ':', color='0.5', lw=1.0)
    for j, p in enumerate(preds):
        if p.box is not None:
            _outline(ax, p.box, p.label, basis, '--', lw=1.0,
                     color='tab:green' if focus.pred_is_tp[j] else 'tab:red')
    handles = [ax.plot([], [], 'o', color=colors[c], ms=4)[0] for c in colors]
    handles += [ax.plot([], [], '-', color='k')[0], ax.plot([], [], ':', color='0.5')[0],
                ax.plot([], [], '--', color='tab:green')[0],
                ax.plot([], [], '--', color='tab:red')[0]]
    names = list(colors) + ['annotated box', 'annotated, unobserved', 'map box (TP)',
                            'map box (FP)']
    ax.legend(handles, names, fontsize=6, loc='upper left', bbox_to_anchor=(1.01, 1.0))
    ax.set_aspect('equal', adjustable='box')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_title('Map over the reference cloud (top-down), tau = %.1f' % tau)
    return _save(fig, path)


def plot_map_topdown(objects: Sequence[Any], path: str, title: str,
                     up: Optional[Sequence[float]] = None) -> str:
    """Top-down picture of a map without ground truth: each object's points and the outline of
    its box in its class's colour, labelled ``label #id``; legend by class.

    Args:
        objects: map objects with ``id``, ``label``, ``points`` ((N, 3) float, metres),
            ``centroid`` ((3,) metres) and ``box`` (OrientedBox, or None), e.g. what
            :func:`semantic_mapping.world.load_map` returns.
        path: the PNG to write (its directory is created).
        title: the picture's title.
        up: (3,) the world's vertical, e.g. the camera's mean "up" for a recording whose world
            frame is not z-up (7-Scenes, TUM); None = world +z.

    Returns:
        ``path``.
    """
    basis = topdown_basis(up)
    colors = _class_colors(sorted({str(o.label) for o in objects}))
    fig = _figure(8.0, 8.0)
    ax = fig.add_subplot(1, 1, 1)
    for o in objects:
        col = colors[str(o.label)]
        _scatter(ax, o.points, basis, s=1.5, color=col)
        if getattr(o, 'box', None) is not None:
            _outline(ax, o.box, str(o.label), basis, '-', color=col, lw=0.8)
        c = np.asarray(o.centroid, dtype=np.float64) @ basis
        ax.text(c[0], c[1], '%s #%d' % (o.label, o.id), fontsize=6, ha='center', color='k')
    handles = [ax.plot([], [], 'o', color=colors[c], ms=4)[0] for c in colors]
    ax.legend(handles, list(colors), fontsize=7, loc='upper left', bbox_to_anchor=(1.01, 1.0))
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('m')
    ax.set_ylabel('m')
    ax.set_title(title)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    return _save(fig, path)


def plot_revisit(first: Sequence[Any], second: Sequence[Any], path: str, title: str = '',
                 removed: Sequence[int] = (), extra_boxes: Sequence[Tuple[str, Any]] = ()
                 ) -> str:
    """Before / after, top-down (world +z up), of a map continued by a second visit: the left
    panel the first map, the right one the second; each object's points and box in its class's
    colour, ``label #id``; on the right the first map's objects that change detection removed
    (``removed`` IDs) as red dashed outlines, and objects new since the first map with a green
    outline.

    Args:
        first, second: map objects (``id``, ``label``, ``points`` (N, 3) metres, ``centroid``,
            ``box``), e.g. :func:`semantic_mapping.world.load_map`'s.
        path: the PNG to write.
        title: the picture's title.
        removed: IDs of ``first`` removed by change detection.
        extra_boxes: (name, OrientedBox) drawn grey and named on the right (e.g. the
            simulator's crate).

    Returns:
        ``path``.
    """
    basis = topdown_basis()
    colors = _class_colors(sorted({str(o.label) for o in list(first) + list(second)}))
    fig = _figure(14.0, 6.5)
    old_ids = {o.id for o in first}
    gone = set(int(i) for i in removed)
    for k, (objects, name) in enumerate(((first, 'first visit: %d objects' % len(first)),
                                         (second, 'after the second visit: %d objects'
                                          % len(second)))):
        ax = fig.add_subplot(1, 2, k + 1)
        for o in objects:
            col = colors[str(o.label)]
            _scatter(ax, o.points, basis, s=1.2, color=col)
            new = k == 1 and o.id not in old_ids
            if getattr(o, 'box', None) is not None:
                _outline(ax, o.box, str(o.label), basis, '-', lw=2.0 if new else 0.8,
                         color='tab:green' if new else col)
            c = np.asarray(o.centroid, dtype=np.float64) @ basis
            ax.text(c[0], c[1], '%s #%d%s' % (o.label, o.id, ' new' if new else ''),
                    fontsize=6, ha='center', color='tab:green' if new else 'k')
        if k == 1:
            for o in first:
                if o.id in gone and getattr(o, 'box', None) is not None:
                    _outline(ax, o.box, str(o.label), basis, '--', lw=1.5, color='tab:red')
                    c = np.asarray(o.centroid, dtype=np.float64) @ basis
                    ax.text(c[0], c[1], 'removed %s #%d' % (o.label, o.id), fontsize=6,
                            ha='center', va='top', color='tab:red')
            for label, box in extra_boxes:
                _outline(ax, box, label, basis, '-', lw=1.5, color='0.4')
                c = np.asarray(box.center, dtype=np.float64) @ basis
                ax.text(c[0], c[1], label, fontsize=6, ha='center', va='bottom', color='0.3')
        ax.set_aspect('equal', adjustable='datalim')
        ax.set_xlabel('x (m)')
        ax.set_ylabel('y (m)')
        ax.set_title(name, fontsize=9)
    handles = [Line2D([], [], marker='o', ls='', ms=4, color=colors[c]) for c in colors]
    handles += [Line2D([], [], ls='--', color='tab:red'), Line2D([], [], color='tab:green')]
    fig.legend(handles, list(colors) + ['removed by change detection', 'new object'],
               loc='lower center', ncol=min(len(handles), 8), fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.14, top=0.9, wspace=0.12)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    return _save(fig, path)


def write_plots(res: EvalResult, out_dir: str, reference: Optional[np.ndarray] = None) -> Dict[str, str]:
    """All five PNGs into ``out_dir``; returns name -> path.

    ``reference`` is the (N, 3) reference cloud for the top-down and the 3D picture; default:
    ``res.reference``, else the union of the ground-truth clouds.
    """
    if reference is None:
        reference = res.reference
    if reference is None:
        gts = [g.points for g in res.ground_truth]
        reference = np.concatenate(gts) if gts else np.zeros((0, 3))
    return {
        'map_vs_tau': plot_map_vs_tau(res, os.path.join(out_dir, 'map_vs_tau.png')),
        'prf_vs_tau': plot_prf_vs_tau(res, os.path.join(out_dir, 'prf_vs_tau.png')),
        'ap_per_class': plot_ap_per_class(res, os.path.join(out_dir, 'ap_per_class.png')),
        'topdown': plot_topdown(res, np.asarray(reference), os.path.join(out_dir, 'topdown.png')),
        'map_3d': render_map_3d(res.predictions, os.path.join(out_dir, 'map_3d.png'),
                                np.asarray(reference),
                                '%d map objects over the reference cloud (grey), two views'
                                % len(res.predictions)),
    }
