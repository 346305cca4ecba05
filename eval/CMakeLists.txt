# eval: the evaluation harness (recall over distance, planar/lateral/orientation errors, ATE, RPE).
add_library(mozard_eval src/evaluation.cpp)
add_library(mozard::eval ALIAS mozard_eval)
target_include_directories(mozard_eval PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(mozard_eval PUBLIC mozard::api mozard::core PRIVATE fmt::fmt nlohmann_json::nlohmann_json)
mozard_target_warnings(mozard_eval)

mozard_add_command(NAME eval SOURCES cli/eval_command.cpp LIBS mozard::eval)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME eval_tests SOURCES tests/evaluation_test.cpp LIBS mozard::eval)
endif()
