# plugins/poles: the pole modality (docs/poles.md): pole extraction from LiDAR scans, a pole
# landmark map layer (generic, merged over sessions), tracking by pole association.
# Eigen only in the library; OpenCV only in the `mozard extract-poles` command (its PNG).
add_library(mozard_poles_core STATIC
  src/pole_extractor.cpp
  src/pole_map.cpp
  src/pole_tracker.cpp
)
target_include_directories(mozard_poles_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_poles_core PUBLIC mozard::api mozard::core)
set_target_properties(mozard_poles_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
mozard_target_warnings(mozard_poles_core)

mozard_add_plugin(NAME poles SOURCES src/poles_plugin.cpp LIBS mozard_poles_core)

find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
mozard_add_command(NAME extract_poles SOURCES cli/extract_poles_command.cpp
  LIBS mozard_poles_core opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(mozard_command_extract_poles SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME poles_tests
    SOURCES tests/extractor_test.cpp tests/map_test.cpp tests/tracker_test.cpp tests/plugin_test.cpp
      tests/kitti_test.cpp
    LIBS mozard_plugin_poles mozard::mapdb mozard::mapdb_import mozard::sim
      mozard_visual)  # the KITTI raw readers (OXTS poses, rig) of the real-scan test
endif()
