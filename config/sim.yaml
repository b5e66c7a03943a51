# Simulator settings (semantic_mapping.sim.simulator.SimConfig; make_sim_bag --config).
scene: lab            # lab (30 objects, 11 classes) | warehouse (185 objects)
seed: 0               # same seed, same recording bit for bit
rate: 30.0            # Hz
width: 640            # pixels; RealSense D435 colour stream at 640x480
height: 480
fx: 615.0             # pixels
fy: 615.0
cx: 319.5
cy: 239.5
noise: realsense      # none | realsense | heavy
noise_overrides: {}   # e.g. {colour_sigma: 0.0, max_range: 4.0} (see sim/noise.py NoiseParams)
speed: 0.4            # base speed, m/s
camera_height: 1.1    # m
pan_amplitude_deg: 45.0
tilt_deg: 22.0        # downward, deg
drift_translation: 0.0  # odometry drift growth, m/s (0 = exact odometry)
drift_yaw_deg: 0.0      # odometry heading drift, deg/s
start_time: 1700000000.0  # stamp of frame 0, s
threads: 0            # ray-casting threads, 0 = all cores
