# Camera node (semantic_mapping.camera.config.CameraConfig). Off in semantic_mapping.launch by
# default (camera:=true turns it on): on the robot the vendor driver or rosbag play publishes.
source: sim           # sim | folder | realsense
rate: 30.0            # Hz (folder; sim uses sim.rate; realsense uses realsense_fps)
folder: ''            # 7-Scenes or TUM RGB-D folder (source folder)
folder_format: auto   # auto | 7scenes | tum
loop: true            # start the folder again at its end
register_depth: auto  # auto | on | off: depth re-projected into the colour camera (auto: 7-Scenes yes, TUM no)
color_intrinsics: []  # colour [fx, fy, cx, cy] px for registration ([] = the format's: 7-Scenes 530.5 530.5 312 239.5)
world_up: []          # the folder's world "up" [x, y, z]; poses rotated so it is the map's +z ([] = as recorded)
publish_tf: true      # the source's poses on /tf, /tf_static
world_frame: map
odom_frame: odom
base_frame: base_link
camera_link_frame: camera_link
optical_frame: camera_color_optical_frame
realsense_serial: ''  # '' = first device
realsense_width: 640
realsense_height: 480
realsense_fps: 30
sim:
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
