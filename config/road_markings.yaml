# Road-marking modality (plugins/road_markings, docs/road_markings.md): the plugin's block, every
# key with its default. Thresholds are in metres, seconds, degrees or ratios of intensity, none
# counts points per sensor. In a localizer config:  plugins: {road_markings: {...this block...}}

# Marking points of a scan: ground returns whose intensity stands out locally (adaptive).
extractor:
  min_range_m: 3.0                # horizontal range from the LiDAR [m]
  max_range_m: 30.0
  ground_cell_m: 0.5              # lowest-point ground grid [m]
  ground_tolerance_m: 0.08        # a ground point lies at most this above its cell's lowest [m]
  max_cell_height_range_m: 0.2    # a cell whose points span more has a wall, car or pole in it: no ground [m]
  ground_plane_tolerance_m: 0.3   # a cell's lowest point this far from the fitted plane: no ground [m]
  background_cell_m: 2.0          # intensity background cells (median over 3 x 3 of them) [m]
  min_contrast_sigmas: 4.0        # above the local median by this many robust sigmas (IQR / 1.349) ...
  min_contrast_ratio: 1.6         # ... and by this factor (scale-free: 0..1 or 0..255 intensities)
  min_background_samples: 20      # ground returns a median needs (statistics; fewer: no markings there)

# Map building (`mozard-map add-session ... --plugins road_markings`).
map:
  max_time_offset_s: 0.1          # a scan this far from the nearest vertex (not interpolated) is dropped
  max_interpolation_gap_s: 0.5    # scans between two vertices this close get the interpolated pose
  cell_m: 0.1                     # accumulation grid in M [m]
  min_observations: 2             # cells whose surroundings fewer scans saw bright are dropped (frames)
  observation_cell_m: 0.5         # ... counted in cells of this size (rings sample paint sparsely) [m]
  cluster_gap_m: 0.3              # cells this close form one group (< the 0.5 m between zebra bars) [m]
  stroke_inlier_m: 0.2            # half width of a straight stroke's band [m]
  stroke_gap_m: 0.4               # a gap this long along a stroke ends it (< the 0.5 m between zebra bars) [m]
  min_stroke_length_m: 0.3        # shorter remainders are dropped [m]
  max_stroke_width_m: 1.0         # [m]
  min_fill: 0.2                   # share of a stroke's rectangle with cells
  line_length_m: 6.0              # chains at least this long are lines, shorter ones patches [m]
  chain_distance_m: 0.5           # strokes whose ends are this close ... [m]
  chain_angle_deg: 15.0           # ... and turn at most this much form one polyline
  simplify_m: 0.05                # polyline simplification (Douglas-Peucker) [m]
  max_element_length_m: 20.0      # longer lines are stored as several elements [m]
  block_m: 16.0                   # processing blocks [m]
  ransac_iterations: 200
  merge: true                     # leave out what the map already has (multi-session merge)
  merge_distance_m: 0.2           # a cell this close to an existing marking is mapped already [m]
  recover_min_m: 0.3              # a dash the map's patches miss this much of is stored whole [m]
  seed: 1

# Tracking per scan.
tracking:
  map_radius_m: 40.0              # map markings queried around the prior [m]
  downsample_m: 0.3               # one input point per cell of this size (their mean) [m]
  blur_m: [0.6, 0.12]             # blur of the painted mask per level, coarse to fine [m]
  max_iterations: 8               # Newton iterations per level
  outlier_weight: 0.1             # likelihood of a point off every marking (vs. on one)
  information_scale: 0.2          # neighbouring points are not independent
  degeneracy_ratio: 0.002         # weaker directions (relative) get no information (as curbs)
  degeneracy_length_m: 10.0       # lever arm that makes yaw comparable to metres [m]
  length_cell_m: 0.5              # cells that measure metres of marking [m]
  min_input_marking_m: 4.0        # marking observed in the frame [m]
  min_map_marking_m: 6.0          # map markings around the prior [m]
  min_explained: 0.5              # mean mask value of the aligned points (share on map paint)
  max_correction_m: 1.5           # [m]
  max_correction_yaw_deg: 5.0
  innovation_gate: true           # the correction must agree with the prior (99.9 % chi-square)
  gate_floor_sigma_m: 0.15        # floor of the prior's x/y sigma in the gate [m]
  gate_floor_sigma_yaw_deg: 1.0
  rival_offsets_m: [3.0, 6.0, 9.0]  # rival starts along the road (both signs) where the prior admits them [m]
  rival_ratio: 0.9                # a distinct rival explaining this share of the solution's: along ambiguous
  same_solution_m: 0.5            # [m]
