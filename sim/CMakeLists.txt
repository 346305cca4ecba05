# sim: the proving ground — synthetic city, sessions with all sensors, world ground truth.
add_library(mozard_sim
  src/world.cpp
  src/drive.cpp
  src/simulator.cpp
  src/sensors.cpp
  src/lidar.cpp
  src/world_json.cpp)
add_library(mozard::sim ALIAS mozard_sim)
target_include_directories(mozard_sim PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_sim PUBLIC mozard::api mozard::core PRIVATE fmt::fmt nlohmann_json::nlohmann_json Threads::Threads)
mozard_target_warnings(mozard_sim)

mozard_add_command(NAME sim SOURCES cli/sim_command.cpp LIBS mozard::sim)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME sim_tests
    SOURCES tests/world_test.cpp tests/session_test.cpp tests/geometry_test.cpp
      tests/sensor_settings_test.cpp tests/lidar_test.cpp
    LIBS mozard::sim nlohmann_json::nlohmann_json)
  # The curb detector of plugins/curbstones on simulated scans (that target is defined later).
  mozard_add_test(NAME sim_lidar_curbs_tests
    SOURCES tests/lidar_curbs_test.cpp
    LIBS mozard::sim mozard_curbstones_core)
  # The command line of `mozard sim` (the binary is defined in tools/).
  mozard_add_test(NAME sim_cli_tests SOURCES tests/sim_cli_test.cpp LIBS)
  target_compile_definitions(sim_cli_tests PRIVATE MOZARD_BIN="$<TARGET_FILE:mozard>")
  add_dependencies(sim_cli_tests mozard)
endif()
