# bench_occupancy: visibility of up to 5000 map points per frame over a map's occupancy layer
# (ours: DDA over cached decoded tiles with the per-frame cache) beside the naive ways (tiles
# decoded every frame; OctoMap's own castRay per point on the whole OcTree).
find_package(octomap REQUIRED)
add_executable(bench_occupancy occupancy_bench.cpp)
target_include_directories(bench_occupancy PRIVATE ${PROJECT_SOURCE_DIR}/bench)
target_include_directories(bench_occupancy SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS})
target_link_libraries(bench_occupancy PRIVATE mozard::mapdb_occupancy mozard::mapdb ${OCTOMAP_LIBRARIES})
mozard_target_warnings(bench_occupancy)
