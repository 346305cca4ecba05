# bench_road_markings: marking extraction against a fixed threshold, marking tracking against
# pcl::IterativeClosestPoint, in one run (docs/road_markings.md, "Speed").
find_package(PCL 1.13 REQUIRED COMPONENTS common registration)
add_executable(bench_road_markings road_markings_bench.cpp)
target_include_directories(bench_road_markings PRIVATE ${PROJECT_SOURCE_DIR}/plugins/road_markings/tests ${PROJECT_SOURCE_DIR}/bench)
target_include_directories(bench_road_markings SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(bench_road_markings PRIVATE ${PCL_DEFINITIONS}
  MOZARD_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
target_link_libraries(bench_road_markings PRIVATE mozard_road_markings_core CLI11::CLI11 ${PCL_LIBRARIES})
mozard_target_warnings(bench_road_markings)
# GCC 12 reports a false -Warray-bounds inside Eigen's SSE loads instantiated by PCL's ICP
# (transformation_estimation_svd / Umeyama); the bench's own code is unaffected.
target_compile_options(bench_road_markings PRIVATE -Wno-array-bounds)
