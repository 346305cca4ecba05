# The main job in its quick form, end to end: simulate, build the map, localize, evaluate, report.
# `mozard demo` exits non-zero when any step fails; the check script asserts the report's content.
add_test(NAME demo_quick
  COMMAND ${CMAKE_COMMAND} -E env bash ${CMAKE_CURRENT_SOURCE_DIR}/check_demo.sh
          $<TARGET_FILE:mozard> ${CMAKE_CURRENT_BINARY_DIR}/demo-quick)
set_tests_properties(demo_quick PROPERTIES TIMEOUT 900 LABELS "demo;slow")
