# mozard_add_command(NAME name SOURCES a.cpp LIBS lib1 lib2)
# Compiles subcommand sources of the `mozard` tool into an OBJECT library (so their static
# registration is kept) and lists it for tools/CMakeLists.txt to link.
# Command-line glue (CLI11 option parsing, printing, calling the libraries) is compiled at
# MOZARD_GLUE_OPTIMIZATION in Release builds. CLI11 (Debian's 2.1) is header-only: a translation
# unit that sets up a few options spends 7-13 s in -O3 code generation for it, half that at -O1,
# and nothing in these files is on a hot path (the libraries they call keep -O3).
# docs/benchmarks.md "Clean build".
set(MOZARD_GLUE_OPTIMIZATION "-O1" CACHE STRING "Optimization flag of command-line glue in Release builds (empty: the build type's)")
function(mozard_glue_optimization target)
  if(MOZARD_GLUE_OPTIMIZATION)
    target_compile_options(${target} PRIVATE $<$<CONFIG:Release>:${MOZARD_GLUE_OPTIMIZATION}>)
  endif()
endfunction()

function(mozard_add_command)
  cmake_parse_arguments(C "" "NAME" "SOURCES;LIBS" ${ARGN})
  set(lib mozard_command_${C_NAME})
  add_library(${lib} OBJECT ${C_SOURCES})
  target_link_libraries(${lib} PUBLIC mozard::core CLI11::CLI11 ${C_LIBS})
  mozard_target_warnings(${lib})
  mozard_glue_optimization(${lib})
  set_property(GLOBAL APPEND PROPERTY MOZARD_COMMAND_LIBS ${lib})
endfunction()
