# The `mozard` tool. Modules add their subcommands as OBJECT libraries with mozard_add_command()
# (cmake/MozardCommands.cmake); they are collected here.
add_subdirectory(demo)

add_executable(mozard mozard/main.cpp)
mozard_glue_optimization(mozard)
target_link_libraries(mozard PRIVATE mozard::core CLI11::CLI11)
target_compile_definitions(mozard PRIVATE MOZARD_VERSION="${PROJECT_VERSION}")
get_property(MOZARD_COMMAND_LIBS GLOBAL PROPERTY MOZARD_COMMAND_LIBS)
foreach(lib ${MOZARD_COMMAND_LIBS})
  target_link_libraries(mozard PRIVATE ${lib})
endforeach()
mozard_target_warnings(mozard)
