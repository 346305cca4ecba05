# An EXPERIMENT of tests/kitti_curbs (docs/evaluation.md, "Curbs on a real drive"), not a default:
# kitti_curbs.yaml with the curb sanity check's P_min lowered from 1.2 to 0.8. Today's detector
# scatters the curb points over ~0.3-0.5 m (the map's spline RMS is 0.32 m), so right alignments
# score 0.9-1.2 per point instead of the 2.3-2.6 of the synthetic suite P_min was chosen on.
plugins:
  curbstones:
    tracking:
      sanity:
        min_score: 0.8
  visual_keypoints:
    features:
      max_features: 2000
