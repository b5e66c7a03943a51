"""Message path: what serializing, deserializing and moving the pipeline's messages costs.

``python -m bench bench_messages`` (or ``python bench/bench_messages.py``):

- in one process (no master): ``serialize`` and ``deserialize`` of the messages one frame sends
  between the nodes: a ``DetectionArray`` (640x480 16UC1 depth, camera_info and 3 or 9 masks
  of 150x120 px, what the detection node publishes) and an ``ObjectArray`` of 3 observations of
  2000 points each (what the mapping node publishes); CPU ms per message.
- through a real master (TCPROS on loopback): a publisher process sends 200 messages at 30 Hz
  (an rgb8 640x480 ``Image``, 0.9 MB, and the DetectionArray above, 0.67 MB) to a subscriber
  process whose callback only counts; the subscriber's and the publisher's CPU per message,
  with the nodes' receive buffer (``semantic_mapping.ros.worker.RECV_BUFFER``) and with the
  16 MiB buffer the nodes used before, three runs of each, interleaved (medians).
"""

from __future__ import annotations

import io
import os
import sys
import tempfile
import time
from typing import Any, Dict, List

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, 'test')]      # bench, and the tests' support package

import numpy as np  # noqa: E402

from bench.common import record, write_results  # noqa: E402

#: messages each transport run sends, their rate (the camera's), and the runs of each buffer
TRANSPORT_MESSAGES = 200
TRANSPORT_HZ = 30.0
TRANSPORT_RUNS = 3
OLD_BUFFER = 1 << 24
MASK_SHAPE = (150, 120)
OBSERVATION_POINTS = 2000


def log(msg: str) -> None:
    print('[bench_messages %s] %s' % (time.strftime('%H:%M:%S'), msg), flush=True)


def detection_array(n_masks: int):
    """A DetectionArray as the detection node publishes it for a 640x480 frame."""
    from semantic_mapping.geometry import CameraIntrinsics
    from semantic_mapping.msg import DetectionArray
    from semantic_mapping.ros import conversions
    from semantic_mapping.types import Instance
    rng = np.random.default_rng(0)
    header = conversions.make_header(1.0, 'camera_color_optical_frame')
    msg = DetectionArray()
    msg.header = header
    mask = np.zeros(MASK_SHAPE, dtype=bool)
    mask[10:-10, 10:-10] = True
    msg.detections = [conversions.instance_to_msg(Instance(
        class_id=56, label='chair', score=0.9, box=(20 * i, 30, MASK_SHAPE[1], MASK_SHAPE[0]),
        mask=mask, track_id=i)) for i in range(n_masks)]
    msg.depth = conversions.depth_to_image(
        rng.integers(500, 4000, size=(480, 640)).astype(np.uint16), header)
    msg.camera_info = conversions.camera_info_from_intrinsics(
        CameraIntrinsics(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480), header)
    return msg


def observation_array(n_objects: int):
    """An ObjectArray of ``n_objects`` observations as the mapping node publishes it."""
    from semantic_mapping.msg import Object, ObjectArray
    from semantic_mapping.ros import conversions
    rng = np.random.default_rng(1)
    header = conversions.make_header(1.0, 'map')
    out = ObjectArray(header=header)
    for i in range(n_objects):
        pts = rng.normal(size=(OBSERVATION_POINTS, 3)).astype(np.float32)
        o = Object(header=header, track_id=i, label='chair', class_id=56, score=0.9)
        o.cloud = conversions.points_to_cloud(pts, header)
        out.objects.append(o)
    return out


def cpu_per_call(fn, repeat: int = 200, warmup: int = 10) -> List[float]:
    """CPU ms of each of ``repeat`` calls of ``fn`` (process time, so other load barely counts)."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        out.append((time.process_time() - t0) * 1e3)
    return out


def in_process(records: List[Dict[str, Any]]) -> None:
    from semantic_mapping.msg import DetectionArray, ObjectArray
    cases = [('DetectionArray 640x480, 3 masks', detection_array(3), DetectionArray),
             ('DetectionArray 640x480, 9 masks', detection_array(9), DetectionArray),
             ('ObjectArray, 3 observations of %d points' % OBSERVATION_POINTS,
              observation_array(3), ObjectArray)]
    for name, msg, cls in cases:
        buf = io.BytesIO()
        msg.serialize(buf)
        raw = buf.getvalue()
        ser = cpu_per_call(lambda: msg.serialize(io.BytesIO()))
        de = cpu_per_call(lambda: cls().deserialize(raw))
        records.append(record('message: %s: serialize' % name, 'ms', ser, bytes=len(raw)))
        records.append(record('message: %s: deserialize' % name, 'ms', de, bytes=len(raw)))
        log('%s: %d bytes, serialize %.3f ms, deserialize %.3f ms (CPU medians)'
            % (name, len(raw), float(np.median(ser)), float(np.median(de))))


# --------------------------------------------------------------------------------- transport

_PUBLISHER = r'''
import sys, time, rospy
sys.path[:0] = [%(root)r]
from bench.bench_messages import detection_array
from sensor_msgs.msg import Image
from semantic_mapping.msg import DetectionArray
kind, n, hz = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
rospy.init_node('bench_messages_pub', disable_signals=True)
if kind == 'image':
    msg = Image(height=480, width=640, encoding='rgb8', step=1920)
    msg.data = bytes(640 * 480 * 3)
else:
    msg = detection_array(3)
pub = rospy.Publisher('/bench_messages', type(msg), queue_size=2)
deadline = time.monotonic() + 30.0
while pub.get_num_connections() == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(1.0)
period = 1.0 / hz
t_next = time.monotonic()
c0 = time.process_time()
for i in range(n):
    msg.header.seq = i
    pub.publish(msg)
    t_next += period
    time.sleep(max(t_next - time.monotonic(), 0.0))
print('PUBLISHER_CPU_MS %%.4f' %% ((time.process_time() - c0) / n * 1e3), flush=True)
time.sleep(2.0)
'''

_SUBSCRIBER = r'''
import sys, time, rospy
sys.path[:0] = [%(root)r]
from sensor_msgs.msg import Image
from semantic_mapping.msg import DetectionArray
kind, n, buff = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rospy.init_node('bench_messages_sub', disable_signals=True)
got = [0, None]
def on_msg(msg):
    got[0] += 1
    if got[1] is None:
        got[1] = time.process_time()
rospy.Subscriber('/bench_messages', Image if kind == 'image' else DetectionArray, on_msg,
                 queue_size=1, buff_size=buff)
deadline = time.monotonic() + 60.0 + n / 30.0
while got[0] < n - 5 and time.monotonic() < deadline:
    time.sleep(0.01)
c1 = time.process_time()
print('SUBSCRIBER %%d %%.4f' %% (got[0], (c1 - got[1]) / max(got[0] - 1, 1) * 1e3
                                if got[1] is not None else -1.0), flush=True)
'''


def _value(path: str, key: str) -> List[str]:
    with open(path, errors='replace') as f:
        for line in f:
            if line.startswith(key):
                return line.split()[1:]
    raise RuntimeError('no %s line in %s:\n%s' % (key, path, open(path).read()[-2000:]))


def transport(records: List[Dict[str, Any]]) -> None:
    from semantic_mapping.ros.worker import RECV_BUFFER
    from support.session import RosSession
    tmp = tempfile.mkdtemp(prefix='bench_messages_')
    scripts = {}
    for name, text in (('pub', _PUBLISHER), ('sub', _SUBSCRIBER)):
        scripts[name] = os.path.join(tmp, name + '.py')
        with open(scripts[name], 'w') as f:
            f.write(text % {'root': ROOT})
    buffers = (('the nodes\' receive buffer', RECV_BUFFER), ('a 16 MiB receive buffer', OLD_BUFFER))
    with RosSession() as ros:
        for kind, what in (('image', 'rgb8 640x480 Image'),
                           ('detections', 'DetectionArray 640x480, 3 masks')):
            sub_ms: Dict[int, List[float]] = {}
            pub_ms: Dict[int, List[float]] = {}
            loads: List[float] = []
            for run in range(TRANSPORT_RUNS):       # the two buffers interleaved
                for _, buff in buffers:
                    tag = '%s_%d_%d' % (kind, buff, run)
                    sub = ros.popen([sys.executable, scripts['sub'], kind,
                                     str(TRANSPORT_MESSAGES), str(buff)], log_name='sub_' + tag)
                    time.sleep(1.0)
                    pub = ros.popen([sys.executable, scripts['pub'], kind,
                                     str(TRANSPORT_MESSAGES), str(TRANSPORT_HZ)],
                                    log_name='pub_' + tag)
                    sub.wait(TRANSPORT_MESSAGES / TRANSPORT_HZ + 90)
                    pub.wait(30)
                    loads.append(round(os.getloadavg()[0], 2))
                    _, ms = _value(ros.log_path('sub_' + tag), 'SUBSCRIBER')
                    sub_ms.setdefault(buff, []).append(float(ms))
                    pub_ms.setdefault(buff, []).append(
                        float(_value(ros.log_path('pub_' + tag), 'PUBLISHER_CPU_MS')[0]))
            for label, buff in buffers:
                params = {'messages_per_run': TRANSPORT_MESSAGES, 'runs': TRANSPORT_RUNS,
                          'hz': TRANSPORT_HZ, 'buff_size': buff, 'load_average_1min': loads}
                records.append(record('transport: %s received with %s: subscriber CPU per message'
                                      % (what, label), 'ms', sub_ms[buff], **params))
                log('%s, %s (%d bytes): subscriber %s ms, publisher %s ms CPU per message (runs)'
                    % (what, label, buff, sub_ms[buff], pub_ms[buff]))
            records.append(record('transport: %s sent: publisher CPU per message' % what, 'ms',
                                  pub_ms[RECV_BUFFER], messages_per_run=TRANSPORT_MESSAGES,
                                  runs=TRANSPORT_RUNS, hz=TRANSPORT_HZ, load_average_1min=loads))


def main() -> None:
    records: List[Dict[str, Any]] = []
    in_process(records)
    transport(records)
    write_results('bench_messages', records)


if __name__ == '__main__':
    main()
