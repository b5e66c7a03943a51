"""Simulator speed: seconds per 640x480 frame (ray casting, noise, the whole frame), per scene,
and the ground-truth backend's time per frame with the exact and the realistic preset.
``python -m bench bench_sim``. (How real the realistic preset is: ``tools/mask_realism``.)"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from bench.common import measure, record, write_results  # noqa: E402
from semantic_mapping.detection.ground_truth import (GroundTruthBackend,  # noqa: E402
                                                     GroundTruthConfig)
from semantic_mapping.sim.noise import apply_colour_noise, apply_depth_noise  # noqa: E402
from semantic_mapping.sim.simulator import SimConfig, Simulator  # noqa: E402


def main() -> None:
    records = []
    for scene in ('lab', 'warehouse'):
        sim = Simulator(SimConfig(scene=scene))
        idx = iter(range(0, 10 ** 6, 37))
        n_obj = len(sim.scene.objects)
        ms = measure(lambda: sim.frame(next(idx)), repeat=20, warmup=2) * 1e3
        records.append(record('sim %s frame (render + noise)' % scene, 'ms', ms, objects=n_obj,
                              size='640x480'))
        T = sim.trajectory.T_map_camera(3.0)
        records.append(record('sim %s ray cast + shade' % scene, 'ms',
                              measure(lambda: sim.renderer.render(T), repeat=20, warmup=2) * 1e3,
                              objects=n_obj))
    f = sim.frame(100)
    rng = np.random.default_rng(0)
    records.append(record('sim noise (realsense preset)', 'ms', measure(
        lambda: (apply_depth_noise(f.exact.depth, f.exact.cos_incidence, sim.noise, rng),
                 apply_colour_noise(f.exact.rgb, sim.noise, rng)), repeat=20, warmup=2) * 1e3))
    n_inst = len(np.unique(f.instance)) - 1
    backend = GroundTruthBackend()
    records.append(record('ground_truth backend infer', 'ms',
                          measure(lambda: backend.infer(f.rgb, f.instance), repeat=20, warmup=2) * 1e3,
                          instances=n_inst))
    real = GroundTruthBackend(GroundTruthConfig(preset='realistic'))
    records.append(record('ground_truth backend infer (realistic preset)', 'ms',
                          measure(lambda: real.infer(f.rgb, f.instance), repeat=20, warmup=2) * 1e3,
                          instances=n_inst))
    write_results('bench_sim', records)


if __name__ == '__main__':
    main()
