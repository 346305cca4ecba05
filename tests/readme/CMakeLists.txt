# The README's loop (sim, create, add-session, replay, eval) run as written, and the same loop on
# the real KITTI raw drive (skipped when ../shared/data is absent).
if(NOT MOZARD_BUILD_TESTS OR NOT TARGET mozard OR NOT TARGET mozard-map)
  return()
endif()
add_test(NAME readme_loop
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_readme_loop.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}
          ${CMAKE_CURRENT_BINARY_DIR}/readme-loop)
set_tests_properties(readme_loop PROPERTIES TIMEOUT 600 LABELS "integration")
add_test(NAME readme_loop_kitti
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_kitti_loop.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}
          ${PROJECT_SOURCE_DIR}/../shared/data/kitti-raw-2011-09-26-part1 ${CMAKE_CURRENT_BINARY_DIR}/kitti-loop)
set_tests_properties(readme_loop_kitti PROPERTIES TIMEOUT 600 LABELS "integration" SKIP_RETURN_CODE 77)
