# mozard_add_test(NAME name SOURCES a.cpp b.cpp LIBS lib1 lib2 [LABELS l1] [TIMEOUT s])
# Builds one GoogleTest executable and registers its tests with CTest.
include(GoogleTest)

# Test code is compiled with less optimization than the libraries it tests (which keep the build
# type's flags): the test binaries were more than half of a clean build's compile time, and the
# work a test does runs mostly in the libraries. docs/benchmarks.md "Clean build".
set(MOZARD_TEST_OPTIMIZATION "-O1" CACHE STRING "Optimization flag of the test binaries in Release builds (empty: the build type's)")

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
  if(MOZARD_TEST_OPTIMIZATION)
    target_compile_options(${T_NAME} PRIVATE $<$<CONFIG:Release>:${MOZARD_TEST_OPTIMIZATION}>)
  endif()
  target_compile_definitions(${T_NAME} PRIVATE
    MOZARD_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    MOZARD_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
  mozard_target_warnings(${T_NAME})
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 300)
  endif()
  gtest_discover_tests(${T_NAME} DISCOVERY_TIMEOUT 60
    PROPERTIES TIMEOUT ${T_TIMEOUT} LABELS "${T_LABELS}")
endfunction()
