# The web view (docs/api.md, "Web view"): the page, its files and the map endpoints it reads,
# served by mozardd and `mozard-map view`. The files are embedded in the binaries at build time.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

set(web_files index.html view.js view.css
  vendor/leaflet-1.9.4/leaflet.js vendor/leaflet-1.9.4/leaflet.css vendor/leaflet-1.9.4/LICENSE)
set(web_sources "")
foreach(f IN LISTS web_files)
  list(APPEND web_sources ${CMAKE_CURRENT_SOURCE_DIR}/${f})
endforeach()
string(REPLACE ";" "|" web_files_arg "${web_files}")
set(web_assets_cpp ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp)
add_custom_command(OUTPUT ${web_assets_cpp}
  COMMAND ${CMAKE_COMMAND} -DOUT=${web_assets_cpp} -DBASE=${CMAKE_CURRENT_SOURCE_DIR}
          -DFILES=${web_files_arg} -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  DEPENDS ${web_sources} ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  COMMENT "Embedding the web view's files"
  VERBATIM)

add_library(mozard_mapdb_web STATIC map_web.cpp ${web_assets_cpp})
target_include_directories(mozard_mapdb_web PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(mozard_mapdb_web PUBLIC mozard::mapdb
  PRIVATE mozard_mapdb_export PkgConfig::HTTPLIB nlohmann_json::nlohmann_json Threads::Threads)
mozard_target_warnings(mozard_mapdb_web)

if(MOZARD_BUILD_TESTS)
  mozard_add_test(NAME mapdb_web_tests SOURCES map_web_test.cpp
    LIBS mozard_mapdb_web mozard::mapdb PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
endif()
