#!/usr/bin/env python3
"""The detector's view: a real frame of the shared clip through the detection node's ~debug_image.

Takes the shared clip's bag (``data/redkitchen/clip.json``: the 7-Scenes redkitchen frames in
``../shared``, depth registered to colour; the bag ``make eval-real`` maps, converted once into
``demo_output/real/cache/`` if missing), starts a ROS master and the detection node
(``detection.launch``: the shared YOLOv8n-seg model on the CPU, ByteTrack, the package's
``config/detection.yaml``), subscribes to ``/detection/debug_image`` (the node draws it only
while someone subscribes) and plays ``--frames`` frames of the bag ending with frame ``--frame``,
slowly enough that the node processes every one of them (ByteTrack follows the objects up to the
picture's frame). The picture is that frame's debug image: masks, boxes and
``#track label score`` as the node publishes them.

Writes ``demo_output/real/detector/debug_image.png`` (the image as published, 640x480) and
``detections.json`` (that frame's detections); ``--docs`` also writes the README's copy,
``docs/detector_real.png``. Exit status 1 when the node published no image for that frame.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from typing import Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'test'))      # the development tooling, test/support

from support import bags  # noqa: E402
from support.pictures import docs_picture  # noqa: E402
from support.session import RosSession  # noqa: E402

from semantic_mapping.paths import shared_path  # noqa: E402

OUT = os.path.join(ROOT, 'demo_output', 'real', 'detector')
CLIP = os.path.join(ROOT, 'data', 'redkitchen', 'clip.json')


def log(msg: str) -> None:
    print('[detector-view %s] %s' % (time.strftime('%H:%M:%S'), msg), flush=True)


def colour_stamps(bag: str) -> list:
    """The header stamps (``rospy.Time``) of the bag's colour images, in bag order, and the
    bag's start time (s)."""
    import rosbag
    with rosbag.Bag(bag) as b:
        stamps = [msg.header.stamp for _, msg, _ in
                  b.read_messages(topics=['/camera/color/image_raw'])]
        return stamps, b.get_start_time()


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument('--frame', type=int, default=269, help="the picture's frame of the clip")
    ap.add_argument('--frames', type=int, default=20,
                    help='frames played, the last one --frame (ByteTrack publishes a track from '
                    'its second frame on)')
    ap.add_argument('--rate', type=float, default=0.05,
                    help='rosbag play rate (slow enough for the CPU detector to take every frame)')
    ap.add_argument('--out', default=OUT, help='where debug_image.png and detections.json go')
    ap.add_argument('--docs', action='store_true',
                    help="also write the README's docs/detector_real.png")
    args = ap.parse_args(argv)
    with open(CLIP, encoding='utf-8') as f:
        clip = json.load(f)
    folder = shared_path(*clip['shared_folder'])
    if not os.path.isdir(folder):
        print('detector-view: %s is missing (shared data: set SEMANTIC_MAPPING_SHARED)' % folder,
              file=sys.stderr)
        return 2
    bag = bags.frames_bag(folder, os.path.join(ROOT, 'demo_output', 'real', 'cache'),
                          int(clip['frames']), quiet=False, extra_args=clip['frames_to_bag'])
    stamps, bag_start = colour_stamps(bag)
    if not 0 <= args.frame < len(stamps) or args.frames < 1:
        ap.error('--frame must be one of the bag\'s %d frames, --frames positive' % len(stamps))
    first = max(args.frame - args.frames + 1, 0)
    target = stamps[args.frame]
    # from half a frame period before the first frame to half one after the picture's frame
    half = 0.5 * (stamps[1] - stamps[0]).to_sec() if len(stamps) > 1 else 0.01
    start = max(stamps[first].to_sec() - bag_start - half, 0.0)
    duration = (target - stamps[first]).to_sec() + 2 * half
    os.makedirs(args.out, exist_ok=True)
    got = {}
    arrived = threading.Event()
    with RosSession() as ros:
        log('ROS master on %s; detection.launch (shared model, CPU)' % ros.uri)
        ros.launch('semantic_mapping', 'detection.launch', ['backend:=onnx'])
        ros.wait_for_nodes(['/detection'], timeout=90)
        ros.init_node('detector_view')
        import rospy
        from sensor_msgs.msg import Image

        from semantic_mapping.msg import DetectionArray
        from semantic_mapping.ros.conversions import image_to_numpy

        def on_image(msg) -> None:
            if msg.header.stamp == target:
                got['image'] = image_to_numpy(msg)
                arrived.set()

        def on_detections(msg) -> None:
            if msg.header.stamp == target:
                got['detections'] = [{'track_id': d.track_id, 'label': d.label,
                                      'score': round(d.score, 3),
                                      'box': [d.box.x_offset, d.box.y_offset, d.box.width,
                                              d.box.height]} for d in msg.detections]
        rospy.Subscriber('/detection/debug_image', Image, on_image, queue_size=5,
                         buff_size=1 << 24)
        rospy.Subscriber('/detection_results', DetectionArray, on_detections, queue_size=5,
                         buff_size=1 << 24)
        time.sleep(2.0)     # the subscriptions connect
        log('rosbag play -r %g %s, frames %d-%d' % (args.rate, os.path.relpath(bag, ROOT),
                                                     first, args.frame))
        ros.run(['rosbag', 'play', '-q', '-r', str(args.rate), '-s', '%.4f' % start, '-u',
                 '%.4f' % duration, bag], timeout=600)
        arrived.wait(60.0)
        time.sleep(1.0)     # the DetectionArray of that frame, published just before
        rospy.signal_shutdown('picture taken')
    if 'image' not in got:
        print('detector-view FAILED: no debug image for the last frame (stamp %.6f)'
              % target.to_sec(), file=sys.stderr)
        return 1
    from PIL import Image as PILImage
    path = os.path.join(args.out, 'debug_image.png')
    PILImage.fromarray(got['image']).save(path)
    with open(os.path.join(args.out, 'detections.json'), 'w', encoding='utf-8') as f:
        json.dump({'bag': os.path.relpath(bag, ROOT), 'frame': args.frame, 'first_frame': first,
                   'stamp': target.to_sec(), 'detections': got.get('detections', [])}, f,
                  indent=1)
    log('frame %d: %d detections; %s' % (args.frame, len(got.get('detections', [])),
                                        os.path.relpath(path, ROOT)))
    for d in got.get('detections', []):
        print('  #%d %s %.2f' % (d['track_id'], d['label'], d['score']))
    if args.docs:
        log('README copy %s' % os.path.relpath(
            docs_picture(path, 'detector_real.png', max_width=640, colours=256), ROOT))
    return 0


if __name__ == '__main__':
    sys.exit(main())
