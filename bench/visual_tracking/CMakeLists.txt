# Visual map tracking per 4-camera frame (precomputed features) and feature extraction per image.
if(MOZARD_BUILD_BENCHMARKS AND TARGET mozard_visual)
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
  add_executable(visual_tracking_bench visual_tracking_bench.cpp)
  target_link_libraries(visual_tracking_bench PRIVATE mozard::visual ${OpenCV_LIBS})
  target_include_directories(visual_tracking_bench PRIVATE
    ${PROJECT_SOURCE_DIR}/plugins/visual_keypoints/tests)
  target_compile_definitions(visual_tracking_bench PRIVATE MOZARD_SHARED_DIR="${MOZARD_SHARED_DIR}")
  mozard_target_warnings(visual_tracking_bench)
endif()

# The reprojection cost: analytic Jacobians vs ceres::AutoDiff (the internal header of the plugin).
if(MOZARD_BUILD_BENCHMARKS AND TARGET mozard_visual)
  add_executable(reprojection_cost_bench reprojection_cost_bench.cpp)
  target_link_libraries(reprojection_cost_bench PRIVATE mozard::visual)  # Ceres comes with it
  target_include_directories(reprojection_cost_bench PRIVATE
    ${PROJECT_SOURCE_DIR}/plugins/visual_keypoints/src
    ${PROJECT_SOURCE_DIR}/plugins/visual_keypoints/tests)
  mozard_target_warnings(reprojection_cost_bench)
endif()

# MOZARD's visual path on the real KITTI stereo drive (skips when ../shared/data is absent):
# plugin stages and the pose-graph update per frame, today's pipeline as the baseline.
if(MOZARD_BUILD_BENCHMARKS AND TARGET mozard_visual AND TARGET mozard_server)
  add_executable(kitti_visual_bench kitti_visual_bench.cpp)
  target_link_libraries(kitti_visual_bench PRIVATE mozard::visual mozard::server)
  target_include_directories(kitti_visual_bench PRIVATE
    ${PROJECT_SOURCE_DIR}/plugins/visual_keypoints/src
    ${PROJECT_SOURCE_DIR}/plugins/visual_keypoints/tests
    ${PROJECT_SOURCE_DIR}/tests/kitti_visual)
  target_compile_definitions(kitti_visual_bench PRIVATE MOZARD_SHARED_DIR="${MOZARD_SHARED_DIR}")
  mozard_target_warnings(kitti_visual_bench)
endif()
