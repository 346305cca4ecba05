# mozard_add_command(NAME name SOURCES a.cpp LIBS lib1 lib2)
# Compiles subcommand sources of the `mozard` tool into an OBJECT library (so their static
# registration is kept) and lists it for tools/CMakeLists.txt to link.
function(mozard_add_command)
  cmake_parse_arguments(C "" "NAME" "SOURCES;LIBS" ${ARGN})
  set(lib mozard_command_${C_NAME})
  add_library(${lib} OBJECT ${C_SOURCES})
  target_link_libraries(${lib} PUBLIC mozard::core CLI11::CLI11 ${C_LIBS})
  mozard_target_warnings(${lib})
  set_property(GLOBAL APPEND PROPERTY MOZARD_COMMAND_LIBS ${lib})
endfunction()
