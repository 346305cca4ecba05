# proto-free-api: the public types shared by host, plugins and clients. Depends on Eigen only.
add_library(mozard_api
  src/pose.cpp
  src/rig.cpp
  src/geodesy.cpp
  src/plugin.cpp
  src/plugin_registry.cpp)
add_library(mozard::api ALIAS mozard_api)
target_include_directories(mozard_api PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(mozard_api PUBLIC Eigen3::Eigen PRIVATE ${CMAKE_DL_LIBS})
mozard_target_warnings(mozard_api)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME api_tests
    SOURCES tests/pose_test.cpp tests/stamp_ids_test.cpp tests/geodesy_rig_test.cpp
            tests/plugin_header_test.cpp
    LIBS mozard::api)
endif()
