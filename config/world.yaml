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
fuse_fragments: true          # objects of one label that a single view matches are fused
support_ratio: 0.1            # reported clouds leave out cells seen in < this x the frames of their best neighbour
# Merged clouds are voxelized and cleaned like the mapping node's (thesis 4.1.3, 4.2)
cleaning:
  voxel_size: 0.03            # m, 0 = off
  sor_nb_neighbors: 20        # statistical outlier removal neighbours, 0 = off
  sor_std_ratio: 2.0
  ror_nb_points: 4            # radius outlier removal: min points within ror_radius, 0 = off
  ror_radius: 0.08            # m
  min_points: 20              # observations with fewer points are refused (slivers at the image edge)
max_observation_points: 200000  # observations with more points are refused (wrong input)
merge_mode: incremental       # clean only what a view adds (with its surroundings); full = re-clean all
# Confirmation and clean-up
confirm_detections: 3         # confirmed once seen in this many frames ...
confirm_window: 10.0          # s ... within this window; unconfirmed older ones are removed
dynamic_labels: [person]      # replaced by their latest observation, not accumulated
dynamic_timeout: 3.0          # s, dynamic objects unseen this long are removed
cleanup_period: 1.0           # s, clean-up thread period, 0 = only via ~clean_up
# Output
publish_rate: 1.0             # Hz, ~objects (and ~markers, ~map_cloud while subscribed), 0 = off
marker_text_size: 0.1         # m, RViz text height
# Persistence (objects.json + object_<id>.ply)
map_dir: ''                   # ~save_map/~load_map paths must lie here; loaded at start-up; '' = off
allow_paths_outside_map_dir: false  # true: ~save_map/~load_map accept paths outside map_dir
autosave_period: 0.0          # s, save to map_dir periodically, 0 = off
save_on_shutdown: true        # save to map_dir when the node stops
