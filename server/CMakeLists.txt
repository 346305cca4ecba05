# server: the localization host (collator, pose graph, estimator, Localizer, replay).
find_package(Ceres REQUIRED)

add_library(mozard_server
  src/factors.cpp
  src/odometry.cpp
  src/pose_graph.cpp
  src/collator.cpp
  src/localizer.cpp)
add_library(mozard::server ALIAS mozard_server)
target_include_directories(mozard_server PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_server
  PUBLIC mozard::api mozard::core Ceres::ceres
  PRIVATE spdlog::spdlog nlohmann_json::nlohmann_json)
mozard_target_warnings(mozard_server)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME server_tests
    SOURCES tests/factors_test.cpp tests/odometry_test.cpp tests/pose_graph_test.cpp
    LIBS mozard::server Ceres::ceres)
endif()
