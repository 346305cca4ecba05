# mapdb: the SQLite map store (library mozard::mapdb), the session importer (mozard::mapdb_import,
# needs the session reader of core) and the admin tool mozard-map.
# The element codec alone (no SQLite): map builders count bytes with it (mozard/mapdb/codec.h).
add_library(mozard_mapdb_codec src/codec.cpp)
add_library(mozard::mapdb_codec ALIAS mozard_mapdb_codec)
target_include_directories(mozard_mapdb_codec PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_mapdb_codec PUBLIC mozard::api)
mozard_target_warnings(mozard_mapdb_codec)

add_library(mozard_mapdb
  src/sqlite.cpp
  src/pg.cpp
  src/pg_store.cpp
  src/sqlite_store.cpp
  src/extract.cpp
  src/schema.cpp
  src/map_store.cpp
  src/session_writer.cpp
  src/tile_cache.cpp)
add_library(mozard::mapdb ALIAS mozard_mapdb)
target_include_directories(mozard_mapdb PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_mapdb PUBLIC mozard::api mozard::mapdb_codec Threads::Threads
  PRIVATE SQLite::SQLite3 PostgreSQL::PostgreSQL nlohmann_json::nlohmann_json)
mozard_target_warnings(mozard_mapdb)

# Adding a session directory to a map (in-process API used by mozard-map, the demo and replay).
add_library(mozard_mapdb_import src/add_session.cpp)
add_library(mozard::mapdb_import ALIAS mozard_mapdb_import)
target_link_libraries(mozard_mapdb_import PUBLIC mozard::mapdb mozard::core)
mozard_target_warnings(mozard_mapdb_import)

# GeoJSON/PLY export and spline sampling (mozard-map export, the web view's curb polylines).
add_library(mozard_mapdb_export STATIC tools/export.cpp)
target_link_libraries(mozard_mapdb_export PUBLIC mozard::mapdb PRIVATE nlohmann_json::nlohmann_json)
mozard_target_warnings(mozard_mapdb_export)

# The web view of a map (mozard-map view, and mozardd's page).
add_subdirectory(web)

# The occupancy layer's codec, visibility and stale tiles (below the host and the plugins).
add_subdirectory(occupancy)

add_executable(mozard-map tools/mozard_map.cpp)
mozard_glue_optimization(mozard-map)
target_link_libraries(mozard-map PRIVATE mozard::mapdb_import mozard_mapdb_export mozard_mapdb_web mozard::mapdb_occupancy
  CLI11::CLI11 nlohmann_json::nlohmann_json)
mozard_link_builtin_plugins(mozard-map)
mozard_target_warnings(mozard-map)
# add-session's default plugin list: the plugins: block of the default localizer config.
target_compile_definitions(mozard-map PRIVATE
  MOZARD_DEFAULT_LOCALIZER_CONFIG="${PROJECT_SOURCE_DIR}/config/localizer.yaml")

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME mapdb_tests
    SOURCES tests/map_store_test.cpp tests/tile_cache_test.cpp tests/codec_test.cpp
    LIBS mozard::mapdb SQLite::SQLite3 PostgreSQL::PostgreSQL)
  target_include_directories(mapdb_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
endif()
