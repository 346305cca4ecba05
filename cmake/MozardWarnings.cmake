# One place for compiler warnings. Every MOZARD target calls mozard_target_warnings().
option(MOZARD_WERROR "Treat warnings as errors (CI turns this on)" OFF)

function(mozard_target_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic)
  if(MOZARD_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
