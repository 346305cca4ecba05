format_version: 1
name: 2019-08-21-a
date: 2019-08-21
conditions: [sunny, summer]
geo_reference: {latitude_deg: 49.01, longitude_deg: 8.42, altitude_m: 115}
rig:
  lidar:
    T_BL: {translation: [0.8, 0, 1.7], rotation_xyzw: [0, 0, 0, 1]}
  cameras:
    - name: front
      model: equidistant
      width: 640
      height: 400
      intrinsics: [300, 300, 320, 200]
      distortion: [0.1, 0.01, 0.001, 0.0001]
      T_BC: {translation: [1, 0, 1.5], rotation_xyzw: [-0.5, 0.5, -0.5, 0.5]}
    - name: rear
      model: pinhole-radtan
      width: 640
      height: 400
      intrinsics: [300, 300, 320, 200]
      distortion: [0.1, 0.01, 0.001, 0.0001, 0.00001]
      T_BC: {translation: [-1, 0, 1.5], rotation_xyzw: [0.5, 0.5, -0.5, -0.5]}
