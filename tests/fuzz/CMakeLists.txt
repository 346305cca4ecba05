# Fuzz targets of every reader and decoder (docs/reliability.md). One source per target, built
#   - in the normal build as ONE regression executable, mozard_fuzz_regress, that runs a target
#     over its seed corpus (corpus/<target>/; ctest test fuzz_<target>): cheap in CI, and a crash
#     input found by fuzzing becomes a regression test by adding it to the corpus;
#   - with -DMOZARD_FUZZ=ON (`make fuzz`: clang-15, ASan + UBSan, its own build folder) as one
#     libFuzzer binary per target, fuzz_<target>, linking only the libraries it needs.
set(MOZARD_FUZZ_TARGETS
  session_yaml tum odometry_csv gnss_csv pcd kitti_bin kpt kitti_raw
  config plugin_config map_payload map_file daemon_json daemon_binary daemon_query c_api)

set(_visual_dir ${PROJECT_SOURCE_DIR}/plugins/visual_keypoints)
find_package(PkgConfig REQUIRED)
pkg_check_modules(FUZZ_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

if(MOZARD_BUILD_TESTS)
  set(sources regress_main.cpp)
  foreach(t ${MOZARD_FUZZ_TARGETS})
    list(APPEND sources ${t}_fuzz.cpp)
  endforeach()
  add_executable(mozard_fuzz_regress ${sources})
  target_include_directories(mozard_fuzz_regress PRIVATE ${PROJECT_SOURCE_DIR}/mapdb/src)
  target_link_libraries(mozard_fuzz_regress PRIVATE mozard::core mozard::visual mozard::mapdb
    mozard_daemon mozard_c PkgConfig::FUZZ_HTTPLIB SQLite::SQLite3)
  mozard_link_builtin_plugins(mozard_fuzz_regress)
  mozard_target_warnings(mozard_fuzz_regress)
  if(MOZARD_UNITY_TESTS)
    set_target_properties(mozard_fuzz_regress PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0)
  endif()
  if(MOZARD_TEST_OPTIMIZATION)  # test code: compiled as the test binaries are (cmake/MozardTesting.cmake)
    target_compile_options(mozard_fuzz_regress PRIVATE $<$<CONFIG:Release>:${MOZARD_TEST_OPTIMIZATION}>)
  endif()
  foreach(t ${MOZARD_FUZZ_TARGETS})
    add_test(NAME fuzz_${t} COMMAND mozard_fuzz_regress ${t} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
    set_tests_properties(fuzz_${t} PROPERTIES TIMEOUT 60 LABELS fuzz)
  endforeach()
endif()

if(MOZARD_FUZZ)
  set(libs_session_yaml mozard::core)
  set(libs_tum mozard::core)
  set(libs_odometry_csv mozard::core)
  set(libs_gnss_csv mozard::core)
  set(libs_pcd mozard::core)
  set(libs_kitti_bin mozard::core)
  set(libs_kpt mozard::core)
  set(libs_kitti_raw mozard::core)       # + kitti_raw.cpp itself, not the whole visual plugin
  set(libs_config mozard_daemon)
  set(libs_plugin_config mozard::core)   # + the built-in plugins
  set(libs_map_payload mozard::mapdb_codec)
  set(libs_map_file mozard::mapdb)
  set(libs_daemon_json mozard_daemon_wire)
  set(libs_daemon_binary mozard_daemon_wire)
  set(libs_daemon_query mozard_daemon_wire PkgConfig::FUZZ_HTTPLIB)
  set(libs_c_api mozard::server mozard::mapdb mozard::core)  # + c_api.cpp itself
  foreach(t ${MOZARD_FUZZ_TARGETS})
    add_executable(fuzz_${t} ${t}_fuzz.cpp)
    target_compile_definitions(fuzz_${t} PRIVATE MOZARD_FUZZ_LIBFUZZER)
    target_include_directories(fuzz_${t} PRIVATE ${PROJECT_SOURCE_DIR}/mapdb/src)
    target_link_libraries(fuzz_${t} PRIVATE ${libs_${t}})
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    mozard_target_warnings(fuzz_${t})
  endforeach()
  target_sources(fuzz_kitti_raw PRIVATE ${_visual_dir}/src/kitti_raw.cpp)
  target_include_directories(fuzz_kitti_raw PRIVATE ${_visual_dir}/include)
  target_sources(fuzz_c_api PRIVATE ${PROJECT_SOURCE_DIR}/server/capi/c_api.cpp)
  mozard_link_builtin_plugins(fuzz_plugin_config)
endif()
