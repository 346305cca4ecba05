# core: configuration reading and the session directory format. Below mapdb, server and plugins.
add_library(mozard_core
  src/config.cpp
  src/console_log.cpp
  src/linalg.cpp
  src/linalg6.cpp
  src/progress.cpp
  src/session.cpp
  src/session_files.cpp)
add_library(mozard::core ALIAS mozard_core)
target_include_directories(mozard_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_core PUBLIC mozard::api CLI11::CLI11 Threads::Threads PRIVATE yaml-cpp spdlog::spdlog)
mozard_target_warnings(mozard_core)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME core_tests
    SOURCES tests/config_test.cpp tests/session_test.cpp tests/session_broken_files_test.cpp
            tests/progress_test.cpp tests/console_log_test.cpp tests/linalg_test.cpp
    LIBS mozard::core spdlog::spdlog)
endif()
