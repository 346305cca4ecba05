# `mozard demo`: the multi-session experiment on the synthetic city (the README's main job).
# The library holds the job, its report and its console progress (the tests link it); the command
# is the CLI on top.
add_library(mozard_demo STATIC demo.cpp report.cpp pipeline.cpp sweep.cpp)
target_include_directories(mozard_demo PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(mozard_demo PUBLIC mozard::sim mozard::eval mozard::server mozard::mapdb_import
  nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)
mozard_target_warnings(mozard_demo)

mozard_add_command(NAME demo SOURCES demo_command.cpp LIBS mozard_demo)
