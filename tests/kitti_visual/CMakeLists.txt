# Integration tests on the real KITTI raw drive (skip when ../shared/data is absent):
#   kitti_visual_test  the plugin driven directly with an in-memory map (the plugin's own path)
#   kitti_visual_replay_test  the real path: map built by mapdb's AddSessionToMap into an SQLite
#                      map file, the query session replayed through the host (server::RunReplay)
if(MOZARD_BUILD_TESTS AND TARGET mozard_visual)
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
  mozard_add_test(NAME kitti_visual_test
    SOURCES kitti_visual_test.cpp
    LIBS mozard::visual ${OpenCV_LIBS}
    LABELS integration
    TIMEOUT 600)
  target_include_directories(kitti_visual_test PRIVATE ${PROJECT_SOURCE_DIR}/plugins/visual_keypoints/tests)
  if(TARGET mozard_server AND TARGET mozard_mapdb_import)
    mozard_add_test(NAME kitti_visual_replay_test
      SOURCES kitti_visual_replay_test.cpp
      LIBS mozard::visual mozard::server mozard::mapdb_import
      LABELS integration
      TIMEOUT 600)
    mozard_link_builtin_plugins(kitti_visual_replay_test)
  endif()
endif()
