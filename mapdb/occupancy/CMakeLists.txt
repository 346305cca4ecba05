# mapdb/occupancy: the occupancy layer below hosts and plugins (docs/occupancy.md): the blob
# codec (scans in M -> per-tile OctoMap blobs -> merged grids), visibility over the decoded tiles
# and the stale-tile detector. OctoMap and zlib only inside the library (no public header has an
# OctoMap type). The map building from a session's scans is the occupancy plugin's.
find_package(octomap REQUIRED)
find_package(ZLIB REQUIRED)
add_library(mozard_mapdb_occupancy STATIC src/occupancy_layer.cpp src/visibility.cpp src/stale_tiles.cpp)
add_library(mozard::mapdb_occupancy ALIAS mozard_mapdb_occupancy)
target_include_directories(mozard_mapdb_occupancy PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_include_directories(mozard_mapdb_occupancy SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS})
target_link_libraries(mozard_mapdb_occupancy PUBLIC mozard::api mozard::core
  PRIVATE ${OCTOMAP_LIBRARIES} ZLIB::ZLIB)
set_target_properties(mozard_mapdb_occupancy PROPERTIES POSITION_INDEPENDENT_CODE ON)
mozard_target_warnings(mozard_mapdb_occupancy)
