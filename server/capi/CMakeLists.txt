# libmozard_c.so: the C ABI (proto-free-api/include/mozard/c_api.h) over the host's Localizer,
# with every built-in plugin linked in. Only the mozard_* symbols are exported.
add_library(mozard_c SHARED c_api.cpp)
target_include_directories(mozard_c PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/proto-free-api/include>)
target_link_libraries(mozard_c PRIVATE mozard::server mozard::mapdb mozard::core)
set_target_properties(mozard_c PROPERTIES
  OUTPUT_NAME mozard_c
  C_VISIBILITY_PRESET hidden
  VISIBILITY_INLINES_HIDDEN ON)
# Keep the C++ internals (Eigen, Ceres, plugins) out of the dynamic symbol table.
target_link_options(mozard_c PRIVATE
  "LINKER:--version-script=${CMAKE_CURRENT_SOURCE_DIR}/exports.map")
mozard_link_builtin_plugins(mozard_c)
mozard_target_warnings(mozard_c)

if(MOZARD_BUILD_TESTS)
  # The C test program: compiled as C, linked only against libmozard_c.so.
  enable_language(C)
  add_executable(c_api_test tests/c_api_test.c)
  set_target_properties(c_api_test PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON)
  target_compile_options(c_api_test PRIVATE -Wall -Wextra -Wpedantic $<$<BOOL:${MOZARD_WERROR}>:-Werror>)
  target_link_libraries(c_api_test PRIVATE mozard_c)
  add_test(NAME c_api_test COMMAND c_api_test ${PROJECT_BINARY_DIR}/tests/daemon/world
           ${PROJECT_SOURCE_DIR}/tests/daemon/localizer.yaml)
  # The map and session come from the daemon_world fixture of tests/daemon.
  set_tests_properties(c_api_test PROPERTIES TIMEOUT 120 FIXTURES_REQUIRED daemon_world)
endif()
