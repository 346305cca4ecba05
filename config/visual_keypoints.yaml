# Visual keypoint modality (plugins/visual_keypoints, docs/visual.md): every key with its default.
# The localizer reads the same block under `plugins: visual_keypoints:` of config/localizer.yaml;
# keys not given there keep these defaults. Unknown keys and out-of-range values are errors with
# file and line.
visual_keypoints:
  landmark_radius_m: 60          # radius of the landmark query around the prior [m]
  max_pose_gap_s: 0.25           # map building: images farther in time from a pose are skipped [s]
  extraction_threads: 2          # images of one frame extracted in parallel (caller included); 1: in turn
  drop_occluded: false           # drop landmarks the map's occupancy layer hides from the cameras (docs/occupancy.md)

  # What a localized frame puts into the pose graph (docs/visual.md, "Graph cost"):
  #   pose                 one pose constraint: the tracker's pose with the information of all its
  #                        inliers (landmarks marginalized); cost independent of the inlier count.
  #                        A frame with fewer than pose_min_inliers inliers gets reprojection
  #                        factors instead (a pose from few points is a poor linearization point)
  #   reprojection_subset  at most factors_per_camera reprojection factors per camera, spread
  #                        over the image (one per cell, best descriptor first)
  #   reprojection         one reprojection factor per inlier (before issue 21)
  graph:
    cost: pose
    pose_min_inliers: 80         # pose only: fewer inliers -> one reprojection factor each; 0: always pose
    factors_per_camera: 40       # reprojection_subset only; >= 4

  # Feature extraction when frames carry images (not precomputed keypoints).
  features:
    detector: orb                # orb (OpenCV) | fast_brief (FAST pyramid + steered BRIEF, ~35 %
                                 #   cheaper) | brisk; build the map with the same (docs/visual.md)
    max_features: 1000           # per image
    pyramid_levels: 5            # pyramid levels (BRISK: octaves = levels / 2); 5 x 1.3: a 2.9x
    scale_factor: 1.3            #   scale range (docs/visual.md)
    fast_threshold: 20           # FAST / BRISK AGAST threshold
    edge_threshold: 19           # border without features [px]
    grid_cols: 0                 # both > 0: keypoints spread over a grid_cols x grid_rows grid
    grid_rows: 0                 #   (fast_brief: of each level; each cell its strongest share); 0 x 0: off

  # 2D-3D map tracking (MapTracker).
  tracker:
    max_landmark_range_m: 80     # landmarks farther from the camera are not projected [m]
    window_sigmas: 3             # search window = this many std devs of the projected prior
    min_window_px: 10            # window radius bounds [px]
    max_window_px: 120
    max_hamming: 64              # largest descriptor distance of a match [bits]
    ratio: 0.9                   # best / second best distance
    ransac_threshold_px: 4       # inlier reprojection error [px]
    ransac_max_iterations: 100
    ransac_confidence: 0.999
    pixel_sigma: 1               # keypoint std dev [px]: weight of the constraints
    huber_px: 2                  # robust loss scale [px]
    refine_iterations: 10        # Gauss-Newton iterations per refinement round
    max_refine_points: 400       # refinement on at most this many spread inliers
    seed_landmarks: 400          # landmarks matched with the prior's windows for a first pose
    refined_window_px: 6         # window around projections with the seed pose [px]
    min_inliers: 10              # success criterion (the paper: 10)
    max_prior_chi2: 22.46        # sanity check: refuse a pose this far from the prior (squared
                                 #   Mahalanobis, 6 dof; 22.46 = chi2 at 0.999); 0: off
    information_scale: 10        # the pose's covariance in that check: (information / this)^-1

  # Landmark map building from a session with known poses (LandmarkMapBuilder).
  mapping:
    max_hamming: 50              # largest descriptor distance of a track link [bits]
    ratio: 0.8                   # best / second best distance of a link
    epipolar_threshold_px: 3     # distance to the epipolar line of the known relative pose [px]
    temporal_window: 2           # link each frame to this many previous frames
    stereo: true                 # link the cameras of one frame to each other
    max_reprojection_px: 2       # per observation after triangulation [px]
    min_parallax_deg: 1          # largest angle between two rays of a track [deg]
    min_track_length: 3          # observations of a landmark
    min_depth_m: 1               # depth range in every observing camera [m]
    max_depth_m: 60
    merge_distance_m: 0.5        # multi-session merge: an existing landmark this close ...
    merge_max_hamming: 40        # ... and this similar is the same landmark

  # Localization without a pose while the estimator initializes (global_match.h; issue 20): the
  # host's position hint (the latest GNSS fix) instead of a prior.
  global:
    enabled: true
    min_radius_m: 30             # landmarks within landmark_radius_m + 3 x the hint's sigma of
    max_radius_m: 150            #   the hint, clamped to [min_radius_m, max_radius_m] [m]
    max_hamming: 50              # largest descriptor distance of a global match [bits]
    ratio: 0.8                   # best / second best over all landmarks
    ransac_iterations: 2000      # multi-camera RANSAC iterations at most
    ransac_threshold_px: 4
    min_inliers: 20              # tracked inliers from the global pose to accept (2x the tracker's)
    max_rival_ratio: 0.6         # a second pose of the other matches with more of the best's inliers: ambiguous
    min_interval_s: 1            # at most one attempt per this interval [s]
