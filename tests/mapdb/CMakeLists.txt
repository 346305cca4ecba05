# Integration tests of the map store: a real map file, real session directories, the real
# mozard-map binary, and a writer process killed with SIGKILL.
if(MOZARD_BUILD_TESTS AND TARGET mozard-map)
  mozard_add_test(NAME mapdb_integration_tests
    SOURCES add_session_test.cpp cli_test.cpp kill_test.cpp
    LIBS mozard::mapdb_import SQLite::SQLite3 PostgreSQL::PostgreSQL nlohmann_json::nlohmann_json
    LABELS integration
    TIMEOUT 180)
  target_include_directories(mapdb_integration_tests PRIVATE ${PROJECT_SOURCE_DIR}/mapdb/tests
    ${PROJECT_SOURCE_DIR}/mapdb/src)
  target_compile_definitions(mapdb_integration_tests PRIVATE
    MOZARD_MAP_BIN="$<TARGET_FILE:mozard-map>")
  add_dependencies(mapdb_integration_tests mozard-map)
endif()
