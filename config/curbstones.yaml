# Curbstone modality (plugins/curbstones, docs/curbstones.md). Defaults are the paper's values
# where it gives one (Schaupp et al., MOZARD, §III); every threshold is in physical units (metres,
# degrees, frames), none counts points, which depend on the sensor.

# Map building: attach curb observations to vertices, parameterize them as cubic B-splines.
map:
  max_time_offset_s: 0.5          # observations farther in time from every vertex are dropped
  voxel_leaf_m: 0.30              # paper: voxel grid, 30 cm, voxel means
  min_voxel_observations: 3       # ours: voxels seen in fewer frames are false detections, dropped ...
  min_voxel_fraction: 0.1         # ... or in fewer than this share of the frames that passed within
  visibility_range_m: 30.0        #   this range [m], when that is less (maps from sparse scans)
  cluster_tolerance_m: 2.0        # paper: Euclidean clustering, 2 m
  min_cluster_voxels: 3           # smaller clusters are noise
  max_subcluster_extent_m: 20.0   # paper: sub-clusters of at most 20 m
  min_length_width_ratio: 2.0     # SVD test (singular value ratio); below: raw points
  resplit_min_extent_m: 8.0       # a failing sub-cluster longer than this is split once more
  wide_segment_width_m: 1.0       # minor-axis width of a "wide" segment (curve, corner, roundabout)
  min_fit_voxels: 8               # fewer: raw points
  control_points_per_m: 0.25      # paper: 0.25 control points per metre ...
  min_control_points: 4           # ... at least 4 ...
  wide_control_points: 20         # ... and 20 for wide segments
  ransac_iterations: 10           # random subsets tried per sub-cluster
  ransac_subset_fraction: 0.3333333333  # paper: one third of the points per iteration
  pdm_iterations: 3               # point-distance minimization (the starting step)
  sdm_iterations: 10              # squared-distance minimization (Wang et al. 2006)
  smoothing_weight: 0.001         # bending energy per fitted point
  inlier_distance_m: 0.30         # "near" in the goodness score GS
  score_sample_spacing_m: 0.30    # spline samples of GS
  min_goodness: 0.5               # GS below this: raw points
  refit_below_goodness: 0.98      # GS below this: refit with wide_control_points (0: never) ...
  refit_min_gain: 0.03            # ... and keep the wide fit when its GS is this much higher
  seed: 1
  merge:                          # ours: a session's curb points along curbs the map already has
    enabled: false                # are left out (the paper keeps every session's; docs/curbstones.md)
    distance: 0.20                # a point within this of an existing curb is along it [m]


# The geometric LiDAR curb detector (`mozard detect-curbs`; stands in for the paper's CNN + LiDAR
# detector). Spinning multi-beam LiDARs, 16-128 beams; tuned on KITTI's HDL-64E against our
# labelled curbs (docs/curbstones.md "Detector"). Unknown keys are an error.
detector:
  method: lines                   # lines (curb lines, ours) | step (the previous detector: raw step
                                  #   points, PCL RANSAC ground; as it was with min_step_m 0.06 and
                                  #   max_side_slope 0.08)
  # rings
  ring_mode: auto                 # order (point order, ring count from the data) | elevation | auto
  min_rings: 8                    # auto: the point order is used when it gives [min_rings, max_rings]
  max_rings: 256
  expected_rings: 64              # elevation binning only (ring_mode elevation, or auto fallback)
  min_elevation_deg: -24.9        # elevation binning range (HDL-64E)
  max_elevation_deg: 2.0
  # region of interest, horizontal range from the LiDAR [m]
  min_range_m: 2.5
  max_range_m: 30.0
  # ground
  ground_cell_m: 2.0              # step: local ground offset per cell [m]
  ground_plane_distance_m: 0.15   # step: RANSAC ground plane inlier distance [m]
  ground_grid_cell_m: 1.0         # lines: cell of the lowest-point ground grid [m]
  ground_max_height_m: 0.25       # higher above ground is not ground; lines: ground clamp to the plane
  # the step along a ring (both methods)
  window_m: 0.40                  # flat side windows along the ring [m]
  max_gap_m: 0.30                 # larger gaps break a ring (occlusion shadows) [m]
  ring_spacing_m: 0.015           # lines: ring points closer than this to the previous are skipped [m]
  min_window_points: 3            # points in each side window
  min_step_m: 0.04                # curb height range [m] (the 2011-09-26 drive's curbs rise 4-9 cm)
  max_step_m: 0.30
  max_side_sigma_m: 0.02          # flatness of both sides (z std. dev.) [m]
  max_face_width_m: 0.6           # horizontal extent of the step along the ring [m]
  max_side_slope: 0.15            # dz/ds of each flat side (a gutter's flank is ~0.1)
  max_low_side_height_m: 0.20     # low side is road [m above ground]
  max_high_side_height_m: 0.45    # high side is pavement, not an obstacle [m above ground]
  # curb lines (lines), in the body frame
  line_inlier_m: 0.15             # candidate-to-line distance of an inlier [m]
  line_min_support_m: 3.0         # metres along the line covered by inliers (0.5 m bins, weighted)
  line_max_gap_m: 12.0            # a larger gap between inliers ends a line's output stretch [m]
  line_max_angle_deg: 25.0        # angle to the vehicle's x axis (curbs along the road)
  line_min_lateral_m: 1.0         # |y| range of the candidates [m]
  line_max_lateral_m: 15.0
  line_max_per_side: 2            # lines searched left and right
  line_iterations: 300            # RANSAC hypotheses per line
  line_spacing_m: 0.10            # output points along each line [m]
  line_extend_min_step_m: 0.025   # weak steps (>= this, or beside an obstacle) on a line extend its
                                  #   output stretches; they start no line [m] (0: off)
  # tracking along the road (lines): each line followed slab by slab in cross-sections of the
  # ground across it (a rise of min_step_m .. max_step_m, low side road, high side no obstacle);
  # the output is the tracked polyline
  track_along_road: true          # false: the straight line over its supported stretches is the output
  track_max_gap_m: 8.0            # tracking ends after this without a rise [m] (12: the real-drive
                                  #   curb loop's first query scan, at a junction, went 1.3 m wrong)
  track_slab_m: 0.5               # a cross-section every this along the curb [m]
  track_window_m: 2.5             # cross-section length where a slab alone shows no rise [m]
  track_bin_m: 0.1                # lowest point per bin of offset across the curb [m]
  track_corridor_m: 1.5           # half width of the cross-sections around the line [m]
  track_max_face_m: 0.3           # a rise climbs within this offset [m]
  track_tolerance_m: 0.3          # rise-to-prediction distance per slab [m]

# Map-tracking per LiDAR frame (CurbTracker, docs/curbstones.md "Tracking").
tracking:
  outlier_ratio: 0.10             # paper: "fixed ratio" of worst-fitting input points removed, then refine
  coarse_min_sigma: 0.20          # [m] cell std. dev. floor of the first, coarse alignment
  coarse_epsilon: 0.01            # its step tolerance (it only starts the refinement; ours)
  information_scale: 0.1          # one measurement per matched NDT cell, 10x the cell variance
  degeneracy_ratio: 0.002         # eigen-directions weaker than this (relative) get no information
  degeneracy_length: 10.0         # lever arm [m] that makes yaw comparable to metres
  cache_size: 8                   # reference map clouds (NDT grids) kept, LRU
  ndt:
    implementation: ours          # ours | pcl (pcl::NormalDistributionsTransform, the paper's)
    resolution: 1.0               # cell size [m]
    min_points_per_cell: 3
    eigen_ratio: 0.01             # Magnusson's covariance clamp
    line_ratio: 0.1               # cells flatter than this give no information along themselves
    min_sigma: 0.10               # [m] floor of a cell std. dev. (refinement)
    outlier_ratio: 0.55           # NDT mixture outlier weight (PCL default)
    max_iterations: 35
    transformation_epsilon: 0.001
    max_step: 1.0                 # [m] per Newton step
    max_step_yaw: 0.15            # [rad] per Newton step
    max_grid_cells: 4000000
  retrieval:
    r_lookup: 15.0                # paper: r_lookup around the prior [m]
    max_yaw_difference_deg: 45.0  # paper: maximum yaw between prior and reference vertex
    either_direction: true        # ours: also vertices driven the other way (false: the paper)
    map_radius: 45.0              # map cloud disc around the reference vertex [m]
    sample_spacing: 0.30          # spline samples, uniform in arc length [m]
    drop_hidden: false            # leave out curb samples the occupancy layer hides from the reference vertex
    sensor_height: 1.8            # the sensor above the vertex for that visibility [m]
  sanity:
    # The paper's "minimum point count" of both clouds, in metres of curb observed (ours; the
    # same for a 16- and a 128-beam LiDAR): cell centroids, each adding the distance to its
    # nearest neighbour up to length_max_gap_m (docs/curbstones.md "Thresholds in physical units").
    min_input_curb_m: 10.0        # [m] curb observed in the frame ...
    min_map_curb_m: 20.0          # [m] ... and in the reference's map cloud
    length_cell_m: 0.5            # [m] cells of that length
    length_max_gap_m: 4.0         # [m] largest gap along a curb it bridges
    min_score: 1.2                # paper: P_min, Magnusson's mean likelihood score
    min_overlap: 0.4              # (ours) partial map: below P_min, accept when this fraction of the
    min_score_partial: 1.6        #   input lies over map curbs and scores this much there
    max_correction: 2.0           # [m] larger corrections are rejected (ours)
    max_correction_yaw_deg: 10.0  # (ours)
    innovation_gate: true         # the correction must agree with the prior (99.9 % chi-square, ours)
    gate_floor_sigma_m: 0.15      # [m] floor of the prior's x/y sigma in the gate
    gate_floor_sigma_yaw_deg: 1.0 # floor of the prior's yaw sigma in the gate
  height:                         # z, roll, pitch from curb-top heights (ours; the paper's NDT is 3-D)
    enabled: true
    cell: 0.5                     # [m] grid cell of the map height field
    max_deviation: 0.15           # [m] pairs this far from the median residual are outliers
    sigma: 0.10                   # [m] std. dev. of one matched cell's height difference
    min_cells: 8                  # fewer distinct cells (4 m of curb) among the pairs: no height
    degeneracy_ratio: 0.01        # directions weaker than this (relative) get no information
    degeneracy_length: 10.0       # [m] lever arm that makes roll/pitch comparable to metres
  ambiguity:                      # ours (issue 20): rival alignments that score nearly as well
    enabled: true
    lateral_offsets: [3.5, 7.0, 10.5, 14.0]  # [m] rival starts shifted by lanes / a street, both sides
    reversed: true                # also the prior turned by 180 deg (alone and with the shifts)
    score_ratio: 0.8              # a rival at this fraction of the solution's score: ambiguous
    same_solution: 0.5            # [m] rivals closer than this are the solution itself
    same_solution_yaw_deg: 5.0
    prior_gate_chi2: 16.27        # rival starts the prior excludes (99.9 %, 3 dof) are not tried
    loose_prior_sigma: 1.0        # [m] a prior with a larger horizontal sigma is loose (GNSS only,
    loose_prior_scale: 2.5        #   or dead reckoning): its sigmas x this for the rival starts and
                                  #   the innovation gate (a GNSS fix in a street is often worse than
                                  #   it reports); a rival that clearly beats the solution (all others
                                  #   < score_ratio of it) and passes P_min over all points is adopted
