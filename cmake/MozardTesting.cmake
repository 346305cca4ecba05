# mozard_add_test(NAME name SOURCES a.cpp b.cpp LIBS lib1 lib2 [LABELS l1] [TIMEOUT s])
# Builds one GoogleTest executable and registers its tests with CTest.
include(GoogleTest)

# Test code is compiled with less optimization than the libraries it tests (which keep the build
# type's flags): the test binaries were more than half of a clean build's compile time, and the
# work a test does runs mostly in the libraries. docs/benchmarks.md "Clean build".
set(MOZARD_TEST_OPTIMIZATION "-O1" CACHE STRING "Optimization flag of the test binaries in Release builds (empty: the build type's)")

# The test binaries share one precompiled header (GoogleTest, Eigen, the standard library): each
# unity test TU otherwise parses the same ~4 s of headers again. The PCH is built once, by the
# object library below, with the flags every test binary uses (REUSE_FROM needs them equal).
option(MOZARD_TEST_PCH "Precompile the headers every test binary includes (faster clean builds)" ON)
if(MOZARD_TEST_PCH)
  set(_pch_src ${PROJECT_BINARY_DIR}/generated/mozard_test_pch.cpp)
  # An executable, not an object library: the test binaries are compiled as position independent
  # executables (-fPIE), and GCC refuses a PCH built with other code-generation settings.
  file(WRITE ${_pch_src} "// Builds the test binaries' precompiled header (cmake/MozardTesting.cmake).\nint main() { return 0; }\n")
  add_executable(mozard_test_pch ${_pch_src})
  target_link_libraries(mozard_test_pch PRIVATE GTest::gtest Eigen3::Eigen)
  target_precompile_headers(mozard_test_pch PRIVATE
    <algorithm> <array> <cmath> <cstdint> <cstdio> <cstring> <functional> <map> <memory> <set>
    <sstream> <string> <unordered_map> <vector>
    <Eigen/Core> <Eigen/Geometry>
    <gtest/gtest.h>)
endif()

# Flags every test binary (and the PCH) is compiled with.
function(_mozard_test_flags target)
  if(MOZARD_TEST_OPTIMIZATION)
    target_compile_options(${target} PRIVATE $<$<CONFIG:Release>:${MOZARD_TEST_OPTIMIZATION}>)
  endif()
  target_compile_definitions(${target} PRIVATE
    MOZARD_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    MOZARD_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
  mozard_target_warnings(${target})
endfunction()
if(MOZARD_TEST_PCH)
  _mozard_test_flags(mozard_test_pch)
endif()

function(mozard_add_test)
  cmake_parse_arguments(T "" "NAME;TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${T_NAME} ${T_SOURCES})
  # A test binary's sources are compiled as one unity translation unit (MOZARD_UNITY_TESTS):
  # they share the same heavy headers (GoogleTest, Eigen, often Ceres), which then are parsed
  # once per binary instead of once per file. docs/benchmarks.md "Clean build".
  if(MOZARD_UNITY_TESTS)
    set_target_properties(${T_NAME} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0)
  endif()
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main)
  target_include_directories(${T_NAME} PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)  # shared test helpers
  _mozard_test_flags(${T_NAME})
  if(MOZARD_TEST_PCH)
    target_precompile_headers(${T_NAME} REUSE_FROM mozard_test_pch)
  endif()
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 300)
  endif()
  gtest_discover_tests(${T_NAME} DISCOVERY_TIMEOUT 60
    PROPERTIES TIMEOUT ${T_TIMEOUT} LABELS "${T_LABELS}")
endfunction()
