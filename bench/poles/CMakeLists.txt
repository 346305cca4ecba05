# bench_poles: pole extraction per real KITTI scan (ours beside a PCL Euclidean clustering of the
# same slab points) and pole tracking per frame (gated beside ungated association).
find_package(PCL 1.13 REQUIRED COMPONENTS common segmentation kdtree search)
add_executable(bench_poles poles_bench.cpp)
target_include_directories(bench_poles PRIVATE ${PROJECT_SOURCE_DIR}/bench)
target_include_directories(bench_poles SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(bench_poles PRIVATE ${PCL_DEFINITIONS}
  MOZARD_SHARED_DIR="${MOZARD_SHARED_DIR}")
target_link_libraries(bench_poles PRIVATE mozard_poles_core ${PCL_LIBRARIES})
mozard_target_warnings(bench_poles)
