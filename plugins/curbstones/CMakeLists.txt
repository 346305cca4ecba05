# plugins/curbstones: the curbstone modality (paper §III).
#   part A (map + detector): bspline, parameterization, detector, `mozard detect-curbs`
#   part B (tracking):       NDT, reference retrieval, tracker, sanity check, CurbstonePlugin
# PCL is used in .cpp files only; public headers depend on Eigen and mozard::api.
find_package(PCL 1.13 REQUIRED COMPONENTS common filters segmentation kdtree search io registration)

# ---- core library: everything of the modality except the plugin class ------------------------
add_library(mozard_curbstones_core STATIC
  # part A: map and detector
  src/bspline.cpp
  src/parameterization.cpp
  src/session_merge.cpp
  src/detector.cpp
  src/curb_labels.cpp
  # part B: tracking
  src/ndt.cpp
  src/pcl_ndt.cpp
  src/reference_retrieval.cpp
  src/sanity_check.cpp
  src/curb_tracker.cpp
  src/height_alignment.cpp
  src/ambiguity.cpp
)
target_include_directories(mozard_curbstones_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_include_directories(mozard_curbstones_core SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(mozard_curbstones_core PRIVATE ${PCL_DEFINITIONS})
target_link_libraries(mozard_curbstones_core PUBLIC mozard::api mozard::core PRIVATE mozard::mapdb_codec ${PCL_LIBRARIES} fmt::fmt)
set_target_properties(mozard_curbstones_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
mozard_target_warnings(mozard_curbstones_core)

# ---- part B: the plugin class -------------------------------------------------------------------
mozard_add_plugin(NAME curbstones SOURCES src/curbstone_plugin.cpp LIBS mozard_curbstones_core)

# ---- part A: the `mozard detect-curbs` command (OpenCV only for its top-down PNG) -----------------
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
mozard_add_command(NAME detect_curbs SOURCES cli/detect_curbs_command.cpp
  LIBS mozard_curbstones_core opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(mozard_command_detect_curbs SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# ---- tests --------------------------------------------------------------------------------------
if(MOZARD_BUILD_TESTS)
  # part A
  mozard_add_test(NAME curbstones_map_tests
    SOURCES tests/bspline_test.cpp tests/parameterization_test.cpp
      tests/map_building_test.cpp tests/session_merge_test.cpp
    LIBS mozard_curbstones_core mozard::mapdb_codec)
  mozard_add_test(NAME curbstones_detector_tests
    SOURCES tests/detector_test.cpp tests/detector_kitti_test.cpp
    LIBS mozard_curbstones_core)
  # part B: tracking
  mozard_add_test(NAME curbstones_ndt_tests
    SOURCES tests/ndt_test.cpp
    LIBS mozard_curbstones_core)
  mozard_add_test(NAME curbstones_tracking_tests
    SOURCES tests/curb_tracker_test.cpp tests/sanity_gate_test.cpp tests/height_alignment_test.cpp
      tests/density_test.cpp tests/ambiguity_test.cpp
    LIBS mozard_curbstones_core)
  mozard_add_test(NAME curbstones_plugin_tests
    SOURCES tests/curbstone_plugin_test.cpp
    LIBS mozard_plugin_curbstones)
endif()
