# The demo's parts on their own: report.html, the lost stretches, the console progress, the logs.
# (mozard_add_test without its helper: the prefix "demo." lets `ctest -R demo` run them too.)
if(NOT MOZARD_BUILD_TESTS)
  return()
endif()
add_executable(demo_unit_tests report_test.cpp open_stretches_test.cpp lidar_mix_test.cpp)
target_link_libraries(demo_unit_tests PRIVATE mozard_demo nlohmann_json::nlohmann_json spdlog::spdlog
  GTest::gtest GTest::gtest_main)
mozard_target_warnings(demo_unit_tests)
gtest_discover_tests(demo_unit_tests TEST_PREFIX "demo." DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 120 LABELS "demo")

# The main job in its quick form, end to end: simulate, build the map, localize, evaluate, report.
# `mozard demo` exits non-zero when any step fails; the check script asserts the report's content,
# the console output (one line per run, no localizer log line) and demo.log.
add_test(NAME demo_quick
  COMMAND ${CMAKE_COMMAND} -E env bash ${CMAKE_CURRENT_SOURCE_DIR}/check_demo.sh
          $<TARGET_FILE:mozard> ${CMAKE_CURRENT_BINARY_DIR}/demo-quick)
set_tests_properties(demo_quick PROPERTIES TIMEOUT 900 LABELS "demo;slow" FIXTURES_SETUP demo_quick_out)

# The report as a person sees it: report.html of demo_quick in headless Chromium (every plot loaded
# and laid out, none overflowing), and a screenshot of the page (demo-quick-report.png beside the
# output). Skipped (exit 77) when Chromium is absent.
add_test(NAME demo_report_browser
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_report_browser.sh ${CMAKE_CURRENT_BINARY_DIR}/demo-quick
          ${CMAKE_CURRENT_BINARY_DIR}/demo-quick-report.png)
set_tests_properties(demo_report_browser PROPERTIES TIMEOUT 300 LABELS "demo" SKIP_RETURN_CODE 77
  FIXTURES_REQUIRED demo_quick_out)
