# World node (semantic_mapping/world): the object map. Loaded as the node's private parameters
# by launch/world.launch; defaults identical to semantic_mapping.world.config.WorldConfig.
frame_id: map                 # fixed frame of the map; observations in another frame are refused
# Re-identification (thesis Algorithm 3)
search_radius: 1.0            # m, candidates have their centroid this close to the new one
dice_threshold: 0.2           # same label: Dice > thr; different label: Dice > 2 * thr
dice_cell: 0.05               # m, occupancy-grid cell size for the Dice
dice_mode: local              # local: Dice with the part of the object near the view | global: whole clouds (thesis)
dice_neighbourhood: 2         # cells around the view that count as the part it could have seen (local)
dice_tolerance: 1             # cells of tolerance for a shared cell (local; 0 = same cell)
track_gap: 2.0                # s, a view goes to the object with its track ID seen this recently; 0 = off
fuse_fragments: true          # objects of one label that a single view matches are fused (checks below)
fuse_requires_contact: true   # ... only when they and the view form one connected piece of dice_cell cells
keep_apart_coobserved: true   # ... never when they were seen as separate detections in one frame
fuse_duplicates: true         # clean-up fuses confirmed objects of one label that pass these checks (no view needed)
cross_label_dice: global      # another label matches by the Dice of the whole clouds (> 2 x thr) | local: dice_mode's
symmetric_dice: true          # local Dice counts shared cells from both sides (a view around a small object is not it)
max_size_ratio: 3.0           # a view with > this x the object's cells is not matched by Dice; 0 = off
# Size prior: no object grows past the largest plausible box side of its class (merges and new
# objects keep the window of that length with the most evidence; fusions and track matches that
# would exceed it are refused). COCO classes, metres; keys with spaces written as underscores.
size_prior: true
default_max_size: 3.0         # m, labels not in class_max_size; 0 = no limit
class_max_size: {
  person: 2.2, bicycle: 2, car: 5.5, motorcycle: 2.6, airplane: 80, bus: 15, train: 30,
  truck: 20, boat: 30, traffic_light: 1.5, fire_hydrant: 1, stop_sign: 1.2, parking_meter: 1.8,
  bench: 3, bird: 1, cat: 1, dog: 1.3, horse: 3, sheep: 1.8, cow: 3, elephant: 7.5, bear: 3,
  zebra: 3, giraffe: 6, backpack: 0.8, umbrella: 1.6, handbag: 0.6, tie: 1.6, suitcase: 1,
  frisbee: 0.35, skis: 2.2, snowboard: 1.9, sports_ball: 0.8, kite: 3, baseball_bat: 1.1,
  baseball_glove: 0.4, skateboard: 1.2, surfboard: 3.5, tennis_racket: 0.8, bottle: 0.45,
  wine_glass: 0.35, cup: 0.3, fork: 0.3, knife: 0.45, spoon: 0.3, bowl: 0.5, banana: 0.4,
  apple: 0.15, sandwich: 0.35, orange: 0.15, broccoli: 0.4, carrot: 0.4, hot_dog: 0.35,
  pizza: 0.6, donut: 0.2, cake: 0.6, chair: 1.3, couch: 3.2, potted_plant: 2, bed: 2.6,
  dining_table: 3, toilet: 1, tv: 2.3, laptop: 0.6, mouse: 0.2, remote: 0.35, keyboard: 0.6,
  cell_phone: 0.25, microwave: 0.8, oven: 1, toaster: 0.5, sink: 1.3, refrigerator: 2,
  book: 0.6, clock: 1, vase: 1, scissors: 0.35, teddy_bear: 1.5, hair_drier: 0.4,
  toothbrush: 0.3}
stray_share: 0.1              # reported cloud/box leave out unconnected pieces with < this share of the evidence; 0 = off
support_ratio: 0.1            # reported clouds leave out cells seen in < this x the frames of their best neighbour
# Merged clouds are voxelized and cleaned like the mapping node's (thesis 4.1.3, 4.2)
cleaning:
  voxel_size: 0.03            # m, 0 = off
  sor_nb_neighbors: 20        # statistical outlier removal neighbours, 0 = off
  sor_std_ratio: 2.0
  ror_nb_points: 4            # radius outlier removal: min points within ror_radius, 0 = off
  ror_radius: 0.08            # m
  min_points: 10              # observations with fewer points are refused (slivers at the image edge; a whole cup seen from the side has ~12 at 3 cm voxels)
max_observation_points: 200000  # observations with more points are refused (wrong input)
merge_mode: incremental       # clean only what a view adds (with its surroundings); full = re-clean all
# Confirmation and clean-up
confirm_detections: 3         # confirmed once seen in this many frames ...
confirm_window: 10.0          # s ... within this window; unconfirmed older ones are removed
dynamic_labels: [person]      # replaced by their latest observation, not accumulated
dynamic_timeout: 3.0          # s, dynamic objects unseen this long are removed
cleanup_period: 1.0           # s, clean-up thread period, 0 = only via ~clean_up
worker_queue: 1               # frames waiting for the update thread (oldest dropped beyond); 1 = newest only
# Change detection (issue #16): confirmed static objects the camera looks through leave the map
change_detection: true        # false = objects stay for ever (thesis); needs mapping view_cell > 0
change_min_frames: 30         # removed after this many frames in a row seen through, not detected ...
change_min_seconds: 2.0       # s ... spanning at least this long
change_through_fraction: 0.8  # a frame sees it through: >= this share of its visible points have depth behind them ...
change_min_visible: 20        # ... and >= this many of its sampled points are visible (in view, with depth, not occluded)
change_depth_margin: 0.15     # m, measured depth this close to a point is its surface
change_max_range: 5.0         # m, farther points are out of range (no evidence)
change_sample_points: 300     # points per object the visibility test uses at most
change_removed_markers: 10.0  # s, removed objects shown in ~markers (ns removed); 0 = off
# Output
publish_rate: 1.0             # Hz, ~objects (and ~markers, ~map_cloud while subscribed), 0 = off
marker_text_size: 0.1         # m, RViz text height
# Persistence (objects.json + object_<id>.ply)
map_dir: ''                   # ~save_map/~load_map paths must lie here; loaded at start-up; '' = off
allow_paths_outside_map_dir: false  # true: ~save_map/~load_map accept paths outside map_dir
autosave_period: 0.0          # s, save to map_dir periodically, 0 = off
save_on_shutdown: true        # save to map_dir when the node stops
