# plugins/road_markings: the road-marking modality (issue 14, docs/road_markings.md).
#   extraction: marking points of a LiDAR scan by adaptive intensity contrast on the ground
#   map:        strokes and polylines per marking, multi-session merge, layer `road_markings`
#   tracking:   the points aligned to the blurred painted mask of the map, Fisher information
# Public headers depend on Eigen and mozard::api only.

add_library(mozard_road_markings_core STATIC
  src/extractor.cpp
  src/geometry.cpp
  src/marking_map.cpp
  src/marking_tracker.cpp
)
target_include_directories(mozard_road_markings_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_road_markings_core PUBLIC mozard::api mozard::core
  PRIVATE mozard::mapdb_codec fmt::fmt)
set_target_properties(mozard_road_markings_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
mozard_target_warnings(mozard_road_markings_core)

mozard_add_plugin(NAME road_markings SOURCES src/road_markings_plugin.cpp
  LIBS mozard_road_markings_core fmt::fmt)

# `mozard extract-markings` (OpenCV only for its top-down PNG).
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
mozard_add_command(NAME extract_markings SOURCES cli/extract_markings_command.cpp
  LIBS mozard_road_markings_core opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(mozard_command_extract_markings SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME road_markings_tests
    SOURCES tests/extractor_test.cpp tests/marking_map_test.cpp tests/marking_tracker_test.cpp
    LIBS mozard_road_markings_core mozard::mapdb_codec)
  mozard_add_test(NAME road_markings_plugin_tests
    SOURCES tests/road_markings_plugin_test.cpp
    LIBS mozard_plugin_road_markings mozard_road_markings_core)
endif()
