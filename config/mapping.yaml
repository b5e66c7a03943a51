# mapping node (semantic_mapping.mapping.MappingConfig): masks + depth -> world-frame object clouds.
# Defaults here are identical to the dataclass's. Lengths in metres, times in seconds.
world_frame: map          # fixed frame of the published objects (tf2 target)
tf_timeout: 0.1           # wait this long for T_world_camera at the image stamp, then drop the frame
tf_cache_time: 10.0       # seconds of tf history kept; older frames are dropped as "too old"
depth_scale: 0.001        # metres per 16UC1 unit (millimetres); 32FC1 is metres already
min_depth: 0.1            # valid depth range; 0, NaN, inf and depth outside it make no point
max_depth: 6.0
undistort: true           # back-project through camera_info's lens distortion D (plumb_bob, rational_polynomial, equidistant); false = K only
erosion_kernel: 5         # square kernel side (pixels) eroding each mask against depth bleeding; 0/1 = off
erosion_iterations: 1     # 0 = off
pixel_stride: 2           # back-project every n-th pixel per direction (1 = all; 2 quarters the work)
voxel_samples: 3          # coarser stride for near objects: ~this many pixels per voxel edge at the mask's median depth; 0 = always pixel_stride
exclusive_masks: true     # a pixel in several detections' masks stays only in the smallest (the cup leaves the table's mask)
background_gap: 0.2       # an empty depth gap this wide behind the object's depth layer: what lies beyond is background, cut; 0 = off
background_min_share: 0.25  # the object's depth layer: the nearest holding at least this share of the mask's pixels
support_cut: true         # cut the horizontal surface the object stands on (floor, table top) and what lies under it
support_up: [0.0, 0.0, 1.0]  # the world frame's up direction (z-up map, REP 103)
support_thickness: 0.01   # half-thickness of a horizontal layer (depth noise)
support_min_share: 0.03  # a horizontal layer holds at least this share of the surface (pixels weighted by depth^2)
support_min_remaining: 0.2  # cut only when at least this share of the surface lies above the support
support_surroundings: 0.15  # own-surface classes: a single layer continuing this far (share of the box's shorter side, >= 8 px) around the mask, more than the scene drops below it, is their floor; 0 = off
own_surface_classes: [bench, chair, couch, bed, dining table, toilet, laptop, tv]  # their own top/seat is a layer: only a layer below another one is their support
min_score: 0.0            # skip detections scored below this (NaN/inf scores always)
max_detections: 100       # map at most this many detections per frame, highest score first; 0 = no limit
box: none                 # per-frame box: none (the world node fits each map object's box) | minimal (Open3D minimal oriented box) | pca
cloud:                    # per-object cleaning (semantic_mapping.cloud.CloudFilterConfig)
  voxel_size: 0.03        # voxel downsampling edge (thesis 0.03); 0 = off
  sor_nb_neighbors: 10    # statistical outlier removal neighbours; 0 = off
  sor_std_ratio: 2.0      # ... outlier beyond mean + ratio * std of the mean neighbour distance
  ror_nb_points: 4        # radius outlier removal: keep points with >= this many others ...; 0 = off
  ror_radius: 0.08        # ... within this radius
  min_points: 5           # objects with fewer cleaned points are dropped (counted)
stamp_jump_reset: 1.0     # clear the tf buffer when /tf or frame stamps jump back this much (bag loop)
view_cell: 8              # ObjectArray.view: nearest depth of each 8x8 pixel block + camera pose (world change detection); 0 = off
worker_queue: 1           # frames waiting for the worker (oldest dropped beyond); 1 = newest only
stats_period: 1.0         # /diagnostics period; 0 = off
stats_log_every: 30.0     # timing log line period; 0 = never
