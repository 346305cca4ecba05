# plugins/occupancy: the occupancy layer (docs/occupancy.md): each session's LiDAR scans integrated
# into OctoMap trees per tile, stored as generic blobs; decoded into merged grids per tile.
# OctoMap and zlib only inside the library (its header has no OctoMap type).
find_package(octomap REQUIRED)
find_package(ZLIB REQUIRED)
add_library(mozard_occupancy_core STATIC src/occupancy_layer.cpp src/visibility.cpp src/stale_tiles.cpp)
target_include_directories(mozard_occupancy_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_include_directories(mozard_occupancy_core SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS})
target_link_libraries(mozard_occupancy_core PUBLIC mozard::api mozard::core
  PRIVATE ${OCTOMAP_LIBRARIES} ZLIB::ZLIB)
set_target_properties(mozard_occupancy_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
mozard_target_warnings(mozard_occupancy_core)

mozard_add_plugin(NAME occupancy SOURCES src/occupancy_plugin.cpp LIBS mozard_occupancy_core)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME occupancy_tests
    SOURCES tests/occupancy_test.cpp
    LIBS mozard_plugin_occupancy mozard::mapdb mozard::mapdb_import)
endif()
