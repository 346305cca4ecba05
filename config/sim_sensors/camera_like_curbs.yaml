# A sparse curb detector whose density does not fall with range (a camera-based detector, or the
# city of another generator: curbs sampled every 0.5 m within 25 m, 30 % dropout, a few false
# detections per frame). `mozard sim --sensors config/sim_sensors/camera_like_curbs.yaml`.
# Keys: docs/simulation.md, "Sensor settings"; keys not given keep the documented levels.
curb_points_per_m: 2.0            # one candidate every 0.5 m of curb ...
curb_detection_probability: 0.7   # ... 30 % of them dropped
lidar_range_m: 25
curb_false_positives: 3
