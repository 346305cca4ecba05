# plugins/occupancy: the occupancy layer's map building (docs/occupancy.md): each session's LiDAR
# scans, posed by the map's vertices, integrated by the layer's builder in mapdb/occupancy
# (mozard::mapdb_occupancy, which also holds the codec, visibility and the stale-tile detector).
add_library(mozard_occupancy_build STATIC src/session_build.cpp)
target_include_directories(mozard_occupancy_build PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_occupancy_build PUBLIC mozard::mapdb_occupancy mozard::api mozard::core)
set_target_properties(mozard_occupancy_build PROPERTIES POSITION_INDEPENDENT_CODE ON)
mozard_target_warnings(mozard_occupancy_build)

mozard_add_plugin(NAME occupancy SOURCES src/occupancy_plugin.cpp LIBS mozard_occupancy_build)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME occupancy_tests
    SOURCES tests/occupancy_test.cpp
    LIBS mozard_plugin_occupancy mozard::mapdb mozard::mapdb_import)
  # The replay's --stale-tiles through the real `mozard` binary (tools/, defined later).
  add_dependencies(occupancy_tests mozard)
  target_compile_definitions(occupancy_tests PRIVATE MOZARD_BIN="$<TARGET_FILE:mozard>")
endif()
