#!/usr/bin/env python3
"""RViz's own main window with a config, its display status written out, a screenshot on request.

    DISPLAY=:N python rviz_runner.py --config config/semantic_mapping.rviz --out DIR

Runs inside an X display (Xvfb; :mod:`support.rviz_view` starts both). The window is librviz's
``VisualizationFrame`` through Debian's ``python3-rviz`` bindings: the same window, displays and
plugins the ``rviz`` executable opens, with the same config loader, so the shipped config is
loaded as RViz loads it. What the executable does not offer is read here:

- every 0.5 s, ``DIR/status.json`` (written whole, then renamed): the fixed frame RViz uses, the
  number of frames it rendered, the whole property tree of its Displays panel (each node
  ``{"name", "value", "children"}``; a display's status is its child ``Status: Ok`` / ``Warn`` /
  ``Error`` with one child per status item, as the panel shows them), and where the 3D view
  and each dock panel lie in the window (``rects``: title -> [x, y, width, height], pixels);
- when the file ``DIR/capture`` appears: the window grabbed from the X server (what a user
  would see, the OpenGL view included) into ``DIR/rviz.png``, a last ``status.json``, exit 0.

Exit status 0 after a capture, 3 when ``--timeout`` seconds passed without one.
"""

import argparse
import json
import os
import sys
import time


def property_tree(prop) -> dict:
    """An rviz ``Property`` and its children as nested dicts (name, value as text, children)."""
    value = prop.getValue()
    return {'name': str(prop.getName()), 'value': '' if value is None else str(value),
            'children': [property_tree(prop.childAt(i)) for i in range(prop.numChildren())]}


def widget_rects(frame) -> dict:
    """Title -> [x, y, width, height] in window pixels of the 3D view (``"render view"``) and of
    every visible dock panel (its title, e.g. an Image display's name)."""
    from python_qt_binding.QtCore import QPoint
    from python_qt_binding.QtWidgets import QDockWidget

    def rect(w):
        p = w.mapTo(frame, QPoint(0, 0))
        return [p.x(), p.y(), w.width(), w.height()]
    out = {}
    central = frame.centralWidget()
    if central is not None:
        out['render view'] = rect(central)
    for dock in frame.findChildren(QDockWidget):
        if dock.isVisible():
            out[str(dock.windowTitle())] = rect(dock)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--config', required=True, help='the .rviz file')
    ap.add_argument('--out', required=True, help='directory for status.json and rviz.png')
    ap.add_argument('--width', type=int, default=1400, help='window width, pixels')
    ap.add_argument('--height', type=int, default=900, help='window height, pixels')
    ap.add_argument('--timeout', type=float, default=600.0, help='seconds to wait for a capture')
    args = ap.parse_args(argv)

    from python_qt_binding.QtCore import QTimer
    from python_qt_binding.QtWidgets import QApplication
    from rviz import bindings as rviz

    os.makedirs(args.out, exist_ok=True)
    app = QApplication([sys.argv[0]])
    frame = rviz.VisualizationFrame()
    frame.setSplashPath('')
    frame.initialize()
    config = rviz.Config()
    rviz.YamlConfigReader().readFile(config, args.config)
    frame.load(config)
    frame.move(0, 0)
    frame.resize(args.width, args.height)
    frame.show()
    manager = frame.getManager()
    started = time.monotonic()
    result = {'code': 3}

    def write_status() -> None:
        status = {'fixed_frame': str(manager.getFixedFrame()),
                  'frame_count': int(manager.getFrameCount()),
                  'window': [frame.width(), frame.height()],
                  'rects': widget_rects(frame),
                  'tree': property_tree(manager.getRootDisplayGroup())}
        path = os.path.join(args.out, 'status.json')
        with open(path + '.tmp', 'w', encoding='utf-8') as f:
            json.dump(status, f, indent=1)
        os.replace(path + '.tmp', path)

    def tick() -> None:
        write_status()
        if os.path.exists(os.path.join(args.out, 'capture')):
            shot = app.primaryScreen().grabWindow(frame.winId(), 0, 0, frame.width(),
                                                  frame.height())
            shot.save(os.path.join(args.out, 'rviz.png'), 'PNG')
            write_status()
            result['code'] = 0
            app.quit()
        elif time.monotonic() - started > args.timeout:
            app.quit()

    timer = QTimer()
    timer.timeout.connect(tick)
    timer.start(500)
    app.exec_()
    return result['code']


if __name__ == '__main__':
    sys.exit(main())
