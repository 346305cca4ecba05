# server: the localization host (collator, pose graph, estimator, Localizer, replay).
find_package(Ceres REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)

add_library(mozard_server
  src/factors.cpp
  src/odometry.cpp
  src/pose_graph.cpp
  src/collator.cpp
  src/localizer.cpp
  src/motion_heading.cpp
  src/replay.cpp)
add_library(mozard::server ALIAS mozard_server)
target_include_directories(mozard_server PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_server
  PUBLIC mozard::api mozard::core Ceres::ceres
  PRIVATE spdlog::spdlog nlohmann_json::nlohmann_json opencv_imgcodecs opencv_core)
target_include_directories(mozard_server PRIVATE ${OpenCV_INCLUDE_DIRS})
mozard_target_warnings(mozard_server)

# `mozard replay`, with every built-in plugin linked into the `mozard` tool.
if(TARGET mozard::mapdb)
  mozard_add_command(NAME replay SOURCES cli/replay_command.cpp
    LIBS mozard::server mozard::mapdb mozard::mapdb_occupancy spdlog::spdlog)
  mozard_link_builtin_plugins(mozard)
endif()

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME server_tests
    SOURCES tests/factors_test.cpp tests/odometry_test.cpp tests/pose_graph_test.cpp
            tests/collator_test.cpp tests/localizer_test.cpp tests/motion_heading_test.cpp tests/plugin_loader_test.cpp
            tests/replay_test.cpp
    LIBS mozard::server Ceres::ceres nlohmann_json::nlohmann_json)
  mozard_link_builtin_plugins(server_tests)

  # Shared plugins for the loader tests: the real gnss_position module (mozard_add_plugin), and
  # test modules whose descriptor lies about its build (fingerprint, ABI) or that has no entry.
  foreach(kind fingerprint abi noentry)
    add_library(mozard_test_plugin_${kind} MODULE tests/test_plugin_module.cpp)
    target_link_libraries(mozard_test_plugin_${kind} PRIVATE mozard::api)
    string(TOUPPER ${kind} kind_upper)
    target_compile_definitions(mozard_test_plugin_${kind} PRIVATE MOZARD_TEST_BREAK_${kind_upper})
    set_target_properties(mozard_test_plugin_${kind} PROPERTIES
      LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/test_plugins/${kind}
      OUTPUT_NAME mozard_broken)
    mozard_target_warnings(mozard_test_plugin_${kind})
    add_dependencies(server_tests mozard_test_plugin_${kind})
  endforeach()
  add_dependencies(server_tests mozard_plugin_gnss_position_module)
  target_compile_definitions(server_tests PRIVATE
    MOZARD_GNSS_PLUGIN_SO="$<TARGET_FILE:mozard_plugin_gnss_position_module>"
    MOZARD_TEST_PLUGIN_DIR="${CMAKE_CURRENT_BINARY_DIR}/test_plugins")
endif()
# The daemon and the C API (their own engineers' folders), once they have a CMakeLists.txt.
foreach(sub daemon capi)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()
