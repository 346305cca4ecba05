# Integration tests of mozardd: the real daemon binary on a loopback port, a simulated session
# fed over HTTP, compared with the replay library on the same data.
if(NOT TARGET mozardd OR NOT TARGET mozard-map OR NOT TARGET mozard_sim)
  return()
endif()
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

set(DAEMON_WORLD ${CMAKE_CURRENT_BINARY_DIR}/world)
add_test(NAME daemon_world
  COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/make_world.sh $<TARGET_FILE:mozard>
          $<TARGET_FILE:mozard-map> ${DAEMON_WORLD})
set_tests_properties(daemon_world PROPERTIES FIXTURES_SETUP daemon_world TIMEOUT 600)

find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
add_executable(daemon_integration_test daemon_integration_test.cpp)
target_link_libraries(daemon_integration_test PRIVATE mozard::server mozard::mapdb mozard::core
  PkgConfig::HTTPLIB nlohmann_json::nlohmann_json GTest::gtest_main Threads::Threads
  opencv_core opencv_imgcodecs PostgreSQL::PostgreSQL)
target_include_directories(daemon_integration_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
# The tests' own PostgreSQL server (mapdb/tests/pg_server.h) for the map-on-PostgreSQL case.
target_include_directories(daemon_integration_test PRIVATE ${PROJECT_SOURCE_DIR}/mapdb/tests)
target_compile_definitions(daemon_integration_test PRIVATE
  MOZARDD_EXE="$<TARGET_FILE:mozardd>" MOZARD_EXE="$<TARGET_FILE:mozard>"
  MOZARD_MAP_EXE="$<TARGET_FILE:mozard-map>"
  DAEMON_TEST_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
mozard_link_builtin_plugins(daemon_integration_test)
mozard_target_warnings(daemon_integration_test)
add_test(NAME daemon_integration_test COMMAND daemon_integration_test)
set_tests_properties(daemon_integration_test PROPERTIES
  FIXTURES_REQUIRED daemon_world TIMEOUT 900 LABELS integration
  ENVIRONMENT "MOZARD_DAEMON_WORLD=${DAEMON_WORLD}")

# The daemon's service in-process against the replay loop, bit for bit (no HTTP, no timing).
add_executable(daemon_determinism_test daemon_determinism_test.cpp)
target_link_libraries(daemon_determinism_test PRIVATE mozard_daemon mozard::server mozard::mapdb
  mozard::core GTest::gtest_main Threads::Threads)
target_compile_definitions(daemon_determinism_test PRIVATE DAEMON_TEST_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
mozard_link_builtin_plugins(daemon_determinism_test)
mozard_target_warnings(daemon_determinism_test)
add_test(NAME daemon_determinism_test COMMAND daemon_determinism_test)
set_tests_properties(daemon_determinism_test PROPERTIES
  FIXTURES_REQUIRED daemon_world TIMEOUT 900 LABELS integration
  ENVIRONMENT "MOZARD_DAEMON_WORLD=${DAEMON_WORLD}")

# The web view (docs/api.md, "Web view"), python3 standard library only: mozard-map view's errors
# and map endpoints; then mozardd's page in headless Chromium while `mozard feed` streams a
# session, and the map-only page (skipped, exit 77, when Chromium is absent).
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME web_view_cli_test
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/web_view_test.py cli
            --mozard-map $<TARGET_FILE:mozard-map> --world ${DAEMON_WORLD})
  set_tests_properties(web_view_cli_test PROPERTIES
    FIXTURES_REQUIRED daemon_world TIMEOUT 120 LABELS integration)
  add_test(NAME web_view_browser_test
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/web_view_test.py browser
            --mozard-map $<TARGET_FILE:mozard-map> --mozardd $<TARGET_FILE:mozardd>
            --mozard $<TARGET_FILE:mozard> --world ${DAEMON_WORLD}
            --localizer ${CMAKE_CURRENT_SOURCE_DIR}/localizer.yaml
            --out ${CMAKE_CURRENT_BINARY_DIR}/web_view)
  set_tests_properties(web_view_browser_test PROPERTIES
    FIXTURES_REQUIRED daemon_world TIMEOUT 180 SKIP_RETURN_CODE 77 LABELS integration)
endif()
