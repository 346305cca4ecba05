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

# The benchmark's command line: wrong arguments are named (it exits 2 before loading any data).
# These tests need the benchmark, so with the tests it is part of the default build.
if(MOZARD_BUILD_BENCHMARKS AND MOZARD_BUILD_TESTS AND TARGET kitti_visual_bench)
  set_target_properties(kitti_visual_bench PROPERTIES EXCLUDE_FROM_ALL FALSE)
  add_test(NAME kitti_visual_bench_unknown_variant COMMAND kitti_visual_bench --variants default,nope)
  set_tests_properties(kitti_visual_bench_unknown_variant PROPERTIES
    PASS_REGULAR_EXPRESSION "--variants: unknown variant 'nope' \\(--list shows them\\)")
  add_test(NAME kitti_visual_bench_bad_repeat COMMAND kitti_visual_bench --repeat 0)
  set_tests_properties(kitti_visual_bench_bad_repeat PROPERTIES PASS_REGULAR_EXPRESSION "--repeat: must be >= 1")
  add_test(NAME kitti_visual_bench_unknown_argument COMMAND kitti_visual_bench --frobnicate)
  set_tests_properties(kitti_visual_bench_unknown_argument PROPERTIES
    PASS_REGULAR_EXPRESSION "unknown or incomplete argument '--frobnicate'")
  add_test(NAME kitti_visual_bench_list COMMAND kitti_visual_bench --list)
  set_tests_properties(kitti_visual_bench_list PROPERTIES PASS_REGULAR_EXPRESSION "baseline .*today")
endif()
