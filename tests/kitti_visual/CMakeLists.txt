# Integration test: a landmark map from every other frame of the real KITTI raw drive, the other
# frames localized against it (skips when ../shared/data is absent).
if(MOZARD_BUILD_TESTS AND TARGET mozard_visual)
  find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
  mozard_add_test(NAME kitti_visual_test
    SOURCES kitti_visual_test.cpp
    LIBS mozard::visual ${OpenCV_LIBS}
    LABELS integration
    TIMEOUT 600)
  target_include_directories(kitti_visual_test PRIVATE ${PROJECT_SOURCE_DIR}/plugins/visual_keypoints/tests)
endif()
