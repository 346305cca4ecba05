# plugins/visual_keypoints: the visual keypoint modality (the VIZARD baseline).
#   mozard_visual                   static library: camera models, features, landmark map building,
#                                   2D-3D map tracking, the plugin class, KITTI raw import
#   mozard_plugin_visual_keypoints  the plugin (built-in, and lib/mozard/plugins/libmozard_visual_keypoints.so)
#   mozard_command_import           `mozard import kitti-raw`
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
find_package(Ceres REQUIRED)
find_package(Threads REQUIRED)

add_library(mozard_visual STATIC
  src/camera.cpp
  src/features.cpp
  src/fast_brief.cpp
  src/map_tracker.cpp
  src/global_match.cpp
  src/map_builder.cpp
  src/visual_keypoints_plugin.cpp
  src/worker_pool.cpp
  src/kitti_raw.cpp)
add_library(mozard::visual ALIAS mozard_visual)
target_include_directories(mozard_visual PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(mozard_visual PUBLIC mozard::api mozard::core Ceres::ceres
  PRIVATE ${OpenCV_LIBS} Threads::Threads)
mozard_target_warnings(mozard_visual)

mozard_add_plugin(NAME visual_keypoints
  SOURCES src/plugin_entry.cpp
  LIBS mozard_visual)

mozard_add_command(NAME import_kitti_raw
  SOURCES cli/import_kitti_raw.cpp
  LIBS mozard_visual)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME visual_keypoints_tests
    SOURCES tests/camera_test.cpp tests/features_test.cpp tests/map_tracker_test.cpp tests/map_builder_test.cpp
            tests/plugin_test.cpp tests/kitti_raw_test.cpp tests/worker_pool_test.cpp
            tests/global_match_test.cpp
    LIBS mozard::visual ${OpenCV_LIBS})
  target_include_directories(visual_keypoints_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src
    ${CMAKE_CURRENT_SOURCE_DIR}/tests)
  target_compile_definitions(visual_keypoints_tests PRIVATE MOZARD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
