# The localization host (server/include/mozard/server/localizer.h): used by `mozard replay` and by
# the daemon. Every key is optional; the values below are the defaults. Unknown keys are errors.
localizer:
  plugin_dir: ""               # where libmozard_<name>.so plugins are searched ("": built-in only)
  collator:
    max_delay_s: 0.2           # [s] sensor-time delay a measurement may arrive late by
    max_queued: 100000         # measurements held at most
  odometry:                    # noise model of the wheel odometry (server/.../odometry.h)
    translation_sigma_per_sqrt_m: 0.03   # [m/sqrt(m)]
    translation_sigma_per_sqrt_s: 0.002  # [m/sqrt(s)] at standstill
    rotation_sigma_per_sqrt_rad: 0.03    # [rad/sqrt(rad)]
    rotation_sigma_per_sqrt_m: 0.002     # [rad/sqrt(m)]
    rotation_sigma_per_sqrt_s: 0.0005    # [rad/sqrt(s)]
    max_step_s: 0.05           # [s] integration step
    max_extrapolation_s: 0.5   # [s] last twist held past its stamp
    max_samples: 10000
  graph:
    window_size: 20            # poses in the sliding window
    max_iterations: 10         # Levenberg-Marquardt iterations per frame
    pose_loss_scale: 3.0       # Huber threshold [sigma] on pose constraints (0: none)
    position_loss_scale: 3.0   # Huber threshold [sigma] on position constraints (0: none)
    compute_covariance: true
    linear_solver: sparse_normal_cholesky  # or dense_normal_cholesky, dense_qr, dense_schur, sparse_schur
    analytic_jacobians: true   # odometry/pose/position factors (false: Ceres automatic differentiation)
    covariance_method: chain   # newest pose's covariance by block-tridiagonal elimination; or sparse
  estimator:
    init_heading: motion             # heading from GNSS fixes against the odometry path (stays
                                     #   initializing until decided); map_vertex: the paper's
    motion_min_fixes: 4              # fixes the motion fit needs at least
    motion_max_yaw_sigma_deg: 2.865  # the fitted heading's 1-sigma must be below this [deg]
    motion_window_m: 150.0           # odometry path length of the fixes kept
    motion_max_fixes: 60
    motion_outlier_sigmas: 3.5       # a fix this many sigmas off the fitted path is an outlier
    motion_min_noise_m: 0.3          # floor of the fixes' noise about the path (from residuals)
    heading_watchdog_deg: 28.65      # decided motion heading this far (or 5 sigma) off -> lost (0: off)
    init_vertex_radius_m: 30.0       # map vertices searched around the GNSS fix (height, tilt)
    init_vertex_match_sigma_deg: 20.0  # before the motion heading is decided, a map vertex whose
                                     # heading it confirms within 3 sigma (sigma <= this) is used
                                     # (0: wait for motion_max_yaw_sigma_deg)
    init_max_gnss_sigma_m: 20.0      # fixes less precise are not used to initialize
    init_yaw_sigma_rad: 0.15         # orientation taken from the nearest map vertex (map_vertex)
    init_roll_pitch_sigma_rad: 0.03
    init_height_sigma_m: 0.5
    init_hint_max_age_s: 5.0         # while initializing, map plugins get the latest fix (this
                                     #   fresh) as a position hint; one that localizes from it
                                     #   (visual global match) initializes the estimator (0: off)
    init_from_plugin_scale: 2.0      # ... with its covariance scaled by this squared
    dead_reckoning_after_s: 1.0      # no accepted map constraint this long -> dead_reckoning
    lost_sigma_m: 3.0                # horizontal 1-sigma beyond this -> lost (re-init from GNSS)
    reinit_heading_gate_rad: 1.6
    restart_gap_s: 2.0               # no measurement this long -> restart (initializing)
    gnss_divergence_m: 15.0          # GNSS watchdog: a fix this far (or 5 sigma) from the estimate
    gnss_divergence_sigmas: 5.0      #   disagrees; this many disagreeing fixes in a row -> lost
    gnss_divergence_fixes: 4

# The modality plugins, in processing order, each with its options block (the plugin's own
# defaults apply to keys not given). `mozard replay --plugins a,b` selects among them; a plugin
# named there but not listed here runs with its defaults.
plugins:
  curbstones: {}
  visual_keypoints: {}       # every key with its default: config/visual_keypoints.yaml
