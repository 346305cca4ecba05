# plugins/visual_keypoints: the visual keypoint modality (the VIZARD baseline).
#   mozard_visual            static library: camera models, features, landmark map building,
#                            2D-3D map tracking, KITTI raw import
#   mozard_plugin_visual_keypoints  the plugin (built-in and libmozard_visual_keypoints.so)
#   mozard_command_import    `mozard import kitti-raw`
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
find_package(Ceres REQUIRED)

add_library(mozard_visual STATIC
  src/camera.cpp)
add_library(mozard::visual ALIAS mozard_visual)
target_include_directories(mozard_visual PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(mozard_visual PUBLIC mozard::api mozard::core Ceres::ceres
  PRIVATE ${OpenCV_LIBS})
mozard_target_warnings(mozard_visual)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME visual_keypoints_tests
    SOURCES tests/camera_test.cpp
    LIBS mozard::visual ${OpenCV_LIBS})
  target_include_directories(visual_keypoints_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
endif()
