# Localizer config of the KITTI curb experiment (tests/kitti_curbs, docs/evaluation.md "Curbs on a
# real drive"): the defaults of config/localizer.yaml, with the visual feature count of the KITTI
# visual experiment (2000 ORB features per 1392x512 image, docs/evaluation.md).
plugins:
  curbstones: {}
  visual_keypoints:
    features:
      max_features: 2000
