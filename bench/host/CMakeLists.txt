# The host's benchmark: graph update time per window size, and replay frames/s per plugin mix.
find_package(Ceres REQUIRED)
add_executable(host_bench host_bench.cpp)
target_link_libraries(host_bench PRIVATE mozard::server mozard::mapdb Ceres::ceres)
mozard_target_warnings(host_bench)
mozard_link_builtin_plugins(host_bench)
