# mozardd: the localization daemon and its HTTP API (docs/api.md), and the `mozard feed` client.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

# The wire format (JSON/binary bodies <-> measurements), shared by the daemon and the feed client.
add_library(mozard_daemon_wire STATIC src/wire.cpp)
target_include_directories(mozard_daemon_wire PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(mozard_daemon_wire PUBLIC mozard::server nlohmann_json::nlohmann_json)
set_target_properties(mozard_daemon_wire PROPERTIES POSITION_INDEPENDENT_CODE ON)
mozard_target_warnings(mozard_daemon_wire)

# The daemon's core (service, metrics, HTTP routes) as a library, so tests can link it.
add_library(mozard_daemon STATIC src/service.cpp src/metrics.cpp src/http_api.cpp
  src/limited_server.cpp)
target_link_libraries(mozard_daemon
  PUBLIC mozard_daemon_wire mozard::server mozard::mapdb mozard::mapdb_occupancy mozard::core
  PRIVATE mozard_mapdb_web PkgConfig::HTTPLIB spdlog::spdlog Threads::Threads)
mozard_target_warnings(mozard_daemon)

add_executable(mozardd src/mozardd_main.cpp)
mozard_glue_optimization(mozardd)
target_link_libraries(mozardd PRIVATE mozard_daemon CLI11::CLI11 spdlog::spdlog Threads::Threads)
mozard_link_builtin_plugins(mozardd)
mozard_target_warnings(mozardd)

# The feed client decodes a session's PNG images (cameras without keypoint files) with OpenCV.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
mozard_add_command(NAME feed SOURCES src/feed_command.cpp
  LIBS mozard_daemon_wire PkgConfig::HTTPLIB opencv_core opencv_imgcodecs)
target_include_directories(mozard_command_feed SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# `mozard abuse`: the bounded load generator of docs/reliability.md (raw sockets, no httplib).
mozard_add_command(NAME abuse SOURCES src/abuse_command.cpp LIBS nlohmann_json::nlohmann_json
  Threads::Threads)

if(MOZARD_BUILD_TESTS)
  # abuse_test: the HTTP layer under the abuse command in one process (no plugins: it also runs
  # in a sanitizer build of the daemon library alone, docs/reliability.md).
  mozard_add_test(NAME daemon_unit_tests
    SOURCES tests/wire_test.cpp tests/metrics_test.cpp tests/abuse_test.cpp
    LIBS mozard_daemon mozard_command_abuse)
endif()
