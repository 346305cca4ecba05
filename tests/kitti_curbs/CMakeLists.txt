# The curb loop on the real KITTI raw drive (skips when ../shared/data is absent):
#   kitti_curbs_test  the real binaries: mozard import kitti-raw (images + Velodyne scans) ->
#                     detect-curbs -> mozard-map add-session (curb map of the even frames' scans
#                     with OXTS poses) -> mozard replay of the odd frames' scans, curbs alone and
#                     with the visual keypoints -> mozard eval; figures against OXTS. MOZARD_KITTI_CURBS_PNG=FILE
#                     renders the top-down picture of docs/evaluation.md.
if(MOZARD_BUILD_TESTS AND TARGET mozard_visual AND TARGET mozard_server AND TARGET mozard-map
   AND TARGET mozard_curbstones_core)
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
  mozard_add_test(NAME kitti_curbs_test
    SOURCES kitti_curbs_test.cpp
    LIBS mozard::visual mozard::server mozard::mapdb mozard_curbstones_core nlohmann_json::nlohmann_json
         ${OpenCV_LIBS}
    LABELS integration
    TIMEOUT 900)
  mozard_link_builtin_plugins(kitti_curbs_test)
  target_compile_definitions(kitti_curbs_test PRIVATE
    MOZARD_EXE="$<TARGET_FILE:mozard>" MOZARD_MAP_EXE="$<TARGET_FILE:mozard-map>")
  add_dependencies(kitti_curbs_test mozard mozard-map)
endif()
