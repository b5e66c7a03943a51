"""RViz, for real: the shipped config opened in RViz under Xvfb during a bag replay, its displays'
own status read back, a screenshot, and the checks that the screenshot is the map
(``make screenshot``, ``test/rostest/rviz.test``).

:func:`capture` runs, in a :class:`~support.session.RosSession` where the pipeline runs
(``semantic_mapping.launch`` with ``use_sim_time``): Xvfb on a free display, RViz's main window
with the config (:mod:`support.rviz_runner`), ``rosbag play --clock`` of the bag while this
process looks up tf ``map -> camera``, then waits until the map has settled and every display
has data, and asks for the screenshot. :func:`check_capture` says whether the result is what a
user should see:

- the config's fixed frame is ``map``, and RViz uses it;
- no display, and not RViz's global status, is in error; every enabled display is ``Ok``;
- every display has data: the markers' namespaces ``boxes`` and ``labels``, points in the map
  cloud received, an image in the detection image display, the camera frame in the TF display;
- tf ``map -> camera`` could be looked up during the replay;
- the 3D view shows the class colour of every confirmed class in the map (the markers and the
  cloud are drawn in :func:`semantic_mapping.colours.class_colour`), not just the background
  and the grid; the image panel shows an image, not its "No Image" placeholder.

The status checks read the tree that :mod:`support.rviz_runner` writes (its format is in that
module's docstring); they are plain functions on it, tested without RViz.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import select
import shutil
import subprocess
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import yaml

from support import ROOT
from support.session import RosSession

#: the shipped RViz config
RVIZ_CONFIG = os.path.join(ROOT, 'config', 'semantic_mapping.rviz')
#: the Debian packages RViz under Xvfb needs (not part of ``make setup``)
APT_PACKAGES = ('rviz', 'python3-rviz', 'xvfb')
#: the camera frame of the simulator's and the frame folders' bags
CAMERA_FRAME = 'camera_color_optical_frame'
#: a pixel counts as a class's colour when every channel is within this of it (0..255)
COLOUR_TOLERANCE = 10
#: pixels of its colour a confirmed class must have in the 3D view
MIN_CLASS_PIXELS = 30


# ------------------------------------------------------------------------- status tree

@dataclasses.dataclass
class DisplayStatus:
    """One row of RViz's Displays panel that has a status.

    Attributes:
        name: the display's name (``Global Status`` for RViz's own).
        enabled: its check box (always True for the global status).
        level: ``Ok``, ``Warn`` or ``Error`` (RViz's words).
        items: status item -> its text, e.g. ``{'Topic': '15 messages received'}``.
        node: the display's subtree (``{"name", "value", "children"}``).
    """

    name: str
    enabled: bool
    level: str
    items: Dict[str, str]
    node: dict


def child(node: Optional[dict], name: str) -> Optional[dict]:
    """The child of a status-tree node with this name, or None."""
    for c in (node or {}).get('children', []):
        if c['name'] == name:
            return c
    return None


def _status_of(node: dict) -> Optional[Tuple[str, Dict[str, str]]]:
    """(level, items) of a node's ``Status: <level>`` child, or None when it has none."""
    for c in node.get('children', []):
        if c['name'].startswith('Status: '):
            return c['name'][len('Status: '):], {i['name']: i['value'] for i in c['children']}
    return None


def display_statuses(tree: dict) -> List[DisplayStatus]:
    """RViz's global status and every display's status, in the panel's order.

    Args:
        tree: the root display group's tree (``status.json``'s ``tree``).
    """
    out = []
    for node in tree.get('children', []):
        if node['name'].startswith('Global Status: '):
            out.append(DisplayStatus('Global Status', True,
                                     node['name'][len('Global Status: '):],
                                     {i['name']: i['value'] for i in node['children']}, node))
            continue
        st = _status_of(node)
        if st is not None:
            out.append(DisplayStatus(node['name'], node['value'] == 'True', st[0], st[1], node))
    return out


def config_displays(config_path: str = RVIZ_CONFIG) -> List[dict]:
    """The displays of an .rviz file (each a dict with ``Class``, ``Name``, ``Enabled``, ...)."""
    with open(config_path, encoding='utf-8') as f:
        cfg = yaml.safe_load(f)
    return list(cfg['Visualization Manager']['Displays'])


def config_fixed_frame(config_path: str = RVIZ_CONFIG) -> str:
    """The ``Fixed Frame`` of an .rviz file's global options."""
    with open(config_path, encoding='utf-8') as f:
        cfg = yaml.safe_load(f)
    return str(cfg['Visualization Manager']['Global Options']['Fixed Frame'])


def missing_data(status: DisplayStatus, display_class: str,
                 camera_frame: str = CAMERA_FRAME) -> Optional[str]:
    """Why a display shows no data yet (None: it has data), by its RViz class.

    - ``rviz/MarkerArray``: its ``Namespaces`` list holds ``boxes`` and ``labels``;
    - ``rviz/PointCloud2``: its ``Topic`` status item counts "N messages received", N > 0
      (that the cloud holds points shows in the screenshot: :func:`check_capture`);
    - ``rviz/Image``: its ``Image`` status item is not "No Image received";
    - ``rviz/TF``: its ``Frames`` list holds ``camera_frame``;
    - other classes (the grid): always have data.
    """
    if display_class == 'rviz/MarkerArray':
        names = {c['name'] for c in (child(status.node, 'Namespaces') or {}).get('children', [])}
        lacking = sorted({'boxes', 'labels'} - names)
        return 'marker namespaces %s not received' % ', '.join(lacking) if lacking else None
    if display_class == 'rviz/PointCloud2':
        text = status.items.get('Topic', '')
        count = text.split(' ', 1)[0]
        return None if count.isdigit() and int(count) > 0 and 'received' in text else \
            'no cloud received (Topic: %r)' % text
    if display_class == 'rviz/Image':
        text = status.items.get('Image', 'No Image received')
        return 'no image (%r)' % text if 'No Image' in text else None
    if display_class == 'rviz/TF':
        frames = {c['name'] for c in (child(status.node, 'Frames') or {}).get('children', [])}
        return None if camera_frame in frames else 'frame %s not in TF (%s)' % (
            camera_frame, ', '.join(sorted(frames - {'All Enabled'})) or 'none')
    return None


def status_problems(status_json: dict, config_path: str = RVIZ_CONFIG,
                    camera_frame: str = CAMERA_FRAME) -> List[str]:
    """Everything that keeps RViz's view from being the map, from its own status (empty: none).

    Args:
        status_json: what :mod:`support.rviz_runner` wrote (``fixed_frame``, ``tree``).
        config_path: the .rviz file it loaded (display classes, the fixed frame).
        camera_frame: the frame the TF display must list.
    """
    problems = []
    want = config_fixed_frame(config_path)
    if want != 'map':
        problems.append('the config\'s fixed frame is %r, not map' % want)
    if status_json.get('fixed_frame') != want:
        problems.append('RViz uses fixed frame %r, the config says %r'
                        % (status_json.get('fixed_frame'), want))
    statuses = {s.name: s for s in display_statuses(status_json['tree'])}
    if 'Global Status' not in statuses:
        problems.append('RViz shows no global status')
    for d in config_displays(config_path):
        if d.get('Enabled', True) and d['Name'] not in statuses:
            problems.append('display %r is not in RViz\'s panel' % d['Name'])
    classes = {d['Name']: d['Class'] for d in config_displays(config_path)}
    for s in statuses.values():
        if not s.enabled:
            continue
        if s.level != 'Ok':
            problems.append('%s: status %s (%s)' % (s.name, s.level, '; '.join(
                '%s: %s' % kv for kv in sorted(s.items.items()))))
        why = missing_data(s, classes.get(s.name, ''), camera_frame)
        if why:
            problems.append('%s: %s' % (s.name, why))
    return problems


# ------------------------------------------------------------------------------- pixels

def colour_pixels(image: np.ndarray, colour: Sequence[int],
                  tolerance: int = COLOUR_TOLERANCE) -> int:
    """Pixels of ``image`` ((H, W, 3) uint8 RGB) whose every channel is within ``tolerance`` of
    ``colour`` ((3,) 0..255)."""
    diff = np.abs(image[..., :3].astype(np.int16) - np.asarray(colour, dtype=np.int16))
    return int((diff <= tolerance).all(axis=-1).sum())


def crop(image: np.ndarray, rect: Sequence[int]) -> np.ndarray:
    """The part ``[x, y, width, height]`` (pixels) of an (H, W, ...) image."""
    x, y, w, h = (int(v) for v in rect)
    return image[max(y, 0):y + h, max(x, 0):x + w]


def class_pixel_counts(image: np.ndarray, labels: Sequence[str],
                       tolerance: int = COLOUR_TOLERANCE) -> Dict[str, int]:
    """Class name -> pixels of its colour (:func:`semantic_mapping.colours.class_colour`)."""
    from semantic_mapping.colours import class_colour
    return {c: colour_pixels(image, class_colour(c), tolerance) for c in sorted(set(labels))}


def image_panel_problem(panel: np.ndarray) -> Optional[str]:
    """Why an Image display's panel ((H, W, 3) uint8 RGB) shows no camera image (None: it
    does): RViz's placeholder is black text on white ("No Image"), which leaves most of the
    panel's pixels pure white or black and few distinct colours."""
    if panel.size == 0:
        return 'the panel is not on screen'
    flat = panel.reshape(-1, 3)
    extreme = ((flat >= 250).all(axis=1) | (flat <= 5).all(axis=1)).mean()
    distinct = len(np.unique(flat // 8, axis=0))
    if extreme > 0.9 or distinct < 64:
        return ('the panel looks like RViz\'s placeholder (%.0f %% white or black, %d colours)'
                % (100 * extreme, distinct))
    return None


# ------------------------------------------------------------------------------- capture

@dataclasses.dataclass
class Capture:
    """What :func:`capture` got.

    Attributes:
        png: the screenshot (full size, the whole RViz window).
        status: the last ``status.json`` (see :mod:`support.rviz_runner`).
        labels: class of every confirmed map object when the screenshot was taken.
        n_objects: map objects then (confirmed or not).
        tf_ok: tf ``map -> camera frame`` was looked up during the replay.
        tf_error: the last lookup's error when it never succeeded.
        waited: seconds spent waiting for every display to have data after the map settled.
        problems_before_capture: :func:`status_problems` when the screenshot was asked for.
    """

    png: str
    status: dict
    labels: List[str]
    n_objects: int
    tf_ok: bool
    tf_error: str
    waited: float
    problems_before_capture: List[str]


def start_xvfb(ros: RosSession, width: int, height: int,
               timeout: float = 20.0) -> Tuple[subprocess.Popen, str]:
    """Xvfb on a display number it picks itself (``-displayfd``); returns (process, ``:N``)."""
    r, w = os.pipe()
    try:
        p = ros.popen(['Xvfb', '-displayfd', str(w), '-screen', '0',
                       '%dx%dx24' % (width, height), '-nolisten', 'tcp'],
                      log_name='xvfb', pass_fds=(w,))
        os.close(w)
        w = -1
        deadline = time.monotonic() + timeout
        text = b''
        while not text.endswith(b'\n'):       # the number, then a newline: both before closing
            ready, _, _ = select.select([r], [], [], max(deadline - time.monotonic(), 0.0))
            chunk = os.read(r, 64) if ready else b''
            if not chunk:
                break
            text += chunk
        number = text.decode().strip()
    finally:
        os.close(r)
        if w >= 0:
            os.close(w)
    if not number.isdigit():
        raise RuntimeError('Xvfb did not start (see %s)' % ros.log_path('xvfb'))
    return p, ':' + number


def _read_status(path: str) -> Optional[dict]:
    try:
        with open(path, encoding='utf-8') as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def capture(ros: RosSession, bag: str, out_dir: str, rate: float = 1.0,
            play_seconds: float = 0.0, config_path: str = RVIZ_CONFIG,
            width: int = 1400, height: int = 900, data_timeout: float = 60.0,
            log=print) -> Capture:
    """Open RViz with ``config_path`` during a replay of ``bag`` and take a screenshot.

    The pipeline must already run in ``ros`` with ``use_sim_time`` (``semantic_mapping.launch``
    with ``world:=true``); this process must not be a ROS node yet (it becomes one).

    Args:
        bag: the recording, played with ``rosbag play --clock -r rate``.
        out_dir: RViz's ``status.json`` and ``rviz.png`` go here.
        play_seconds: play only the bag's first seconds (0 = all of it).
        width, height: RViz's window (and the virtual screen), pixels.
        data_timeout: seconds to wait, after the map has settled, for every display to have
            data (the screenshot is taken anyway after that; :func:`check_capture` says why).
        log: progress lines go here.

    Raises:
        RuntimeError: Xvfb, RViz or ``rosbag play`` failed.
    """
    if shutil.which('Xvfb') is None or importlib.util.find_spec('rviz') is None:
        raise RuntimeError('RViz under Xvfb needs the Debian packages %s: make apt-view'
                           % ', '.join(APT_PACKAGES))
    os.makedirs(out_dir, exist_ok=True)
    for name in ('capture', 'rviz.png', 'status.json'):
        if os.path.exists(os.path.join(out_dir, name)):
            os.remove(os.path.join(out_dir, name))
    _, display = start_xvfb(ros, width, height)
    log('Xvfb on %s; RViz with %s' % (display, os.path.relpath(config_path, ROOT)))
    env = dict(ros.env, DISPLAY=display)
    runner = ros.popen([sys.executable, os.path.join(os.path.dirname(__file__), 'rviz_runner.py'),
                        '--config', config_path, '--out', out_dir, '--width', str(width),
                        '--height', str(height)], log_name='rviz', env=env)
    status_path = os.path.join(out_dir, 'status.json')
    deadline = time.monotonic() + 60.0
    while _read_status(status_path) is None:
        if runner.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError('RViz did not come up (exit %s); see %s'
                               % (runner.poll(), ros.log_path('rviz')))
        time.sleep(0.2)
    ros.init_node('rviz_view')
    import rospy
    import tf2_ros
    from support.world_client import WorldClient
    world = WorldClient(timeout=60.0)
    buffer = tf2_ros.Buffer(cache_time=rospy.Duration(60.0))
    listener = tf2_ros.TransformListener(buffer)     # fills ``buffer`` from /tf while it lives
    time.sleep(2.0)     # RViz's subscriptions connect
    cmd = ['rosbag', 'play', '--clock', '-q', '-r', str(rate)]
    if play_seconds > 0:
        cmd += ['-u', str(play_seconds)]
    log(' '.join(cmd + [os.path.relpath(bag, ROOT)]))
    play = ros.popen(cmd + [bag], log_name='rosbag_play')
    tf_ok, tf_error = False, 'no lookup made'
    while play.poll() is None:
        try:
            buffer.lookup_transform('map', CAMERA_FRAME, rospy.Time(0))
            tf_ok = True
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException,
                tf2_ros.ExtrapolationException) as exc:
            tf_error = str(exc)
        time.sleep(0.5)
    listener.unregister()
    if play.returncode != 0:
        raise RuntimeError('rosbag play exited with %d; see %s'
                           % (play.returncode, ros.log_path('rosbag_play')))
    n = world.wait_settled(timeout=60.0, quiet=4.0)
    log('bag played; %d objects in the map; waiting for every display to have data' % n)
    t0 = time.monotonic()
    problems = ['no status yet']
    while time.monotonic() - t0 < data_timeout:
        status = _read_status(status_path)
        problems = status_problems(status, config_path) if status else ['no status']
        if not problems:
            break
        time.sleep(1.0)
    waited = time.monotonic() - t0
    time.sleep(2.0)     # a publish period of the world node more: the last markers are drawn
    labels = [o.label for o in world.get_all(confirmed_only=True)]
    open(os.path.join(out_dir, 'capture'), 'w').close()
    try:
        code = runner.wait(60.0)
    except subprocess.TimeoutExpired:
        raise RuntimeError('RViz did not take the screenshot; see %s' % ros.log_path('rviz'))
    if code != 0 or not os.path.exists(os.path.join(out_dir, 'rviz.png')):
        raise RuntimeError('RViz exited with %s without a screenshot; see %s'
                           % (code, ros.log_path('rviz')))
    return Capture(os.path.join(out_dir, 'rviz.png'), _read_status(status_path) or {}, labels, n,
                   tf_ok, '' if tf_ok else tf_error, waited, problems)


def check_capture(cap: Capture, config_path: str = RVIZ_CONFIG,
                  image_display: str = 'Detections') -> List[Tuple[str, bool, str]]:
    """The checks of the module docstring on a capture: (name, passed, detail) each."""
    from PIL import Image
    shot = np.asarray(Image.open(cap.png).convert('RGB'))
    rects = cap.status.get('rects', {})
    problems = status_problems(cap.status, config_path) if cap.status else ['no status']
    out = [('fixed frame map', cap.status.get('fixed_frame') == 'map'
            and config_fixed_frame(config_path) == 'map',
            'config %r, RViz %r' % (config_fixed_frame(config_path),
                                    cap.status.get('fixed_frame'))),
           ('displays ok, with data', not problems, '; '.join(problems) or 'every display Ok'),
           ('tf map -> %s' % CAMERA_FRAME, cap.tf_ok, cap.tf_error or 'looked up')]
    view = crop(shot, rects['render view']) if 'render view' in rects else shot[:0]
    counts = class_pixel_counts(view, cap.labels)
    lacking = [c for c, k in counts.items() if k < MIN_CLASS_PIXELS]
    out.append(('class colours in the 3D view', bool(counts) and not lacking,
                ', '.join('%s %d' % kv for kv in counts.items()) or 'no confirmed object'))
    panel = crop(shot, rects[image_display]) if image_display in rects else shot[:0]
    why = image_panel_problem(panel)
    out.append(('detection image shown', why is None, why or 'an image'))
    return out
