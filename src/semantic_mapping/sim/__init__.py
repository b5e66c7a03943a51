"""RGB-D simulator with exact ground truth (ROS-free).

Scenes of COCO-class objects built from primitives (:mod:`.scene`), a robot-like camera
trajectory (:mod:`.trajectory`), CPU ray casting with Open3D (:mod:`.render`), sensor noise
(:mod:`.noise`) and ground-truth export (:mod:`.ground_truth`); :class:`.simulator.Simulator`
ties them together frame by frame.
"""
