# Pole modality (plugins/poles, docs/poles.md): street lamps, sign posts, traffic lights, bollards
# and tree trunks from raw LiDAR scans, as landmarks of a map layer, tracked by association.
# Every key with its default; every threshold in metres, degrees or shares, none counts points.
# As a block of the localizer config: `plugins: poles: {...}` (config/localizer.yaml).

# Map poles the host's occupancy layer hides from the LiDAR (a building, a wall between them) are
# dropped before association (docs/occupancy.md); a host without the service hides nothing.
drop_hidden: false

# Extraction from one scan (used by map building and tracking alike).
extractor:
  max_range_m: 40.0       # horizontal range of the points used [m]
  min_range_m: 2.5        # closer points are the vehicle [m]
  ground_cell_m: 2.0      # the ground: lowest point of this cell and its 8 neighbours [m]
  cell_m: 0.2             # occupancy grid cell [m]
  slab_min_m: 0.3         # isolation is judged from this above ground: above curbs ... [m]
  slab_max_m: 3.25        # ... up to this: above car roofs and hedges [m]
  layer_m: 0.5            # ... per layer this high (0.25 m bins) [m]
  min_isolated_m: 0.7     # a pole is isolated over at least this much height [m]
  max_diameter_m: 0.8     # a pole's footprint fits in this (per layer) [m]
  isolation_m: 0.6        # the ring this wide around it must be free in a layer (walls, cars, hedges) [m]
  max_neighbour_share: 0.0  # share of that ring something else may occupy
  min_height_m: 0.7       # its column rises at least this high above ground [m]
  max_base_m: 0.6         # ... from at most this above ground [m]
  max_gap_m: 0.8          # largest vertical gap in its column [m]
  min_confidence: 0.3     # column coverage x clearness around it (0..1)

# Map building: the poles of a session, merged with the map's.
map:
  cluster_radius_m: 0.5     # a detection joins the session's pole this close [m]
  min_detection_ratio: 0.2  # kept when detected in this share of the scans within max_range_m (and twice)
  merge_radius_m: 0.7       # a session's pole re-observes a map pole this close [m]
  max_time_offset_s: 0.2    # scans farther in time from every vertex are not used [s]

# Tracking: association gated by the prior, a planar pose from two or more poles.
tracking:
  map_radius_m: 50.0          # map poles queried around the prior [m]
  min_confidence: 0.3         # detections used
  detection_sigma_m: 0.1      # 1-sigma of a detection against its map pole, per axis [m]
  gate_chi2: 13.82            # association gate (chi-square, 2 dof: 99.9 %)
  prior_min_sigma_m: 0.1      # floors on the prior's sigma in the gates [m]
  prior_min_yaw_sigma_deg: 1.0
  prior_max_sigma_m: 5.0      # a looser prior is not tracked [m]
  inlier_m: 0.4               # an associated pole within this after the correction is an inlier [m]
  max_pairs: 60               # candidate pairs kept (closest in gate distance)
  min_inliers: 2              # poles that must agree (a planar pose needs two)
  max_rms_m: 0.25             # RMS of the inliers [m]
  innovation_chi2: 16.27      # the correction's gate against the prior (chi-square, 3 dof: 99.9 %)
  rival_distance_m: 1.0       # another correction this far (or rival_yaw_deg) away is a rival [m]
  rival_yaw_deg: 2.0
  rival_ratio: 0.8            # a rival explaining this share of the inliers: ambiguous, rejected
  max_sigma_m: 1.0            # directions less certain get no information [m]
  degeneracy_length_m: 10.0   # yaw scaled by this to compare with metres [m]
  information_scale: 1.0
