# bench_curb_tracking: our NDT against pcl::NormalDistributionsTransform on the same curb clouds.
find_package(PCL 1.13 REQUIRED COMPONENTS common registration)
add_executable(bench_curb_tracking curb_tracking_bench.cpp)
target_include_directories(bench_curb_tracking PRIVATE
  ${PROJECT_SOURCE_DIR}/plugins/curbstones/tests ${PROJECT_SOURCE_DIR}/bench)
target_include_directories(bench_curb_tracking SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(bench_curb_tracking PRIVATE ${PCL_DEFINITIONS})
target_link_libraries(bench_curb_tracking PRIVATE mozard_curbstones_core ${PCL_LIBRARIES})
mozard_target_warnings(bench_curb_tracking)

# bench_curb_map: map building on a simulated session, spline/fallback per sub-cluster and road type.
add_executable(bench_curb_map curb_map_quality.cpp)
target_link_libraries(bench_curb_map PRIVATE mozard_curbstones_core mozard::sim fmt::fmt)
mozard_target_warnings(bench_curb_map)
