# The map store benchmark: a generated street-network map, radius queries through the tile cache
# and uncached, a tile-index baseline, insert rate, file size and bytes per km (docs/benchmarks.md).
if(TARGET mozard::mapdb)
  add_executable(mapdb_bench mapdb_bench.cpp)
  target_link_libraries(mapdb_bench PRIVATE mozard::mapdb SQLite::SQLite3 CLI11::CLI11)
  mozard_target_warnings(mapdb_bench)
endif()

# Both backends side by side (needs a PostgreSQL server: --pg URL; docs/benchmarks.md).
if(TARGET mozard::mapdb)
  add_executable(mapdb_backends_bench backends_bench.cpp)
  target_include_directories(mapdb_backends_bench PRIVATE ${PROJECT_SOURCE_DIR}/bench)
  target_link_libraries(mapdb_backends_bench PRIVATE mozard::mapdb PostgreSQL::PostgreSQL CLI11::CLI11)
  mozard_target_warnings(mapdb_backends_bench)
endif()
