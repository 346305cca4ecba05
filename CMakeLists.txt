cmake_minimum_required(VERSION 3.22)
project(mozard VERSION 0.1.0 LANGUAGES C CXX)

# ---- build policy -------------------------------------------------------------------------------
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(MOZARD_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(MOZARD_NATIVE "Compile with -march=native (host and plugins must agree; off by default)" OFF)
option(MOZARD_BUILD_TESTS "Build the tests" ON)
option(MOZARD_BUILD_BENCHMARKS "Configure the benchmarks (built by the target 'benchmarks', not by default)" ON)
option(MOZARD_UNITY_TESTS "Compile each test binary as one translation unit (faster clean builds)" ON)
option(MOZARD_FUZZ "Build the libFuzzer targets of tests/fuzz (clang, with MOZARD_SANITIZE; make fuzz)" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM AND NOT CMAKE_CXX_COMPILER_LAUNCHER)  # a launcher given with -D wins
  # The test binaries' precompiled header (cmake/MozardTesting.cmake) is cacheable only with
  # these sloppiness settings (ccache manual, "Precompiled headers").
  set(_ccache ${CMAKE_COMMAND} -E env CCACHE_SLOPPINESS=pch_defines,time_macros ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${_ccache})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${_ccache})
endif()

# mold links the ~45 executables of a build several times faster than GNU ld (Debian's mold;
# scripts/setup.sh installs it); without it the default linker is used.
option(MOZARD_MOLD "Link with mold when it is installed" ON)
find_program(MOLD_PROGRAM mold)
if(MOZARD_MOLD AND MOLD_PROGRAM AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  add_link_options(-fuse-ld=mold)
endif()

if(MOZARD_SANITIZE)
  # Eigen (Memory.h) turns EIGEN_MALLOC_ALREADY_ALIGNED off when __SANITIZE_ADDRESS__ is defined
  # and then frees through handmade_aligned_free (reads the pointer stored before the block).
  # Debian's libceres.a and libpcl_*.so are built without ASan, so they allocate Eigen matrices
  # with plain malloc; our inline destructors (ceres::GradientChecker::ProbeResults,
  # pcl::VoxelGridCovariance::Leaf) then freed them the handmade way: a heap-buffer-overflow
  # that is an allocator mismatch between us and the libraries, not a bug in MOZARD.
  # Pin the value the libraries were compiled with (glibc x86-64, 16-byte Eigen alignment);
  # ASan's malloc returns 16-byte aligned blocks too. See docs/benchmarks.md "Tests under sanitizers".
  if(MOZARD_NATIVE)
    message(FATAL_ERROR "MOZARD_SANITIZE and MOZARD_NATIVE together: -march=native raises Eigen's "
      "alignment above the 16 bytes malloc guarantees, so EIGEN_MALLOC_ALREADY_ALIGNED=1 is unsafe")
  endif()
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(MOZARD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang" OR NOT MOZARD_SANITIZE)
    message(FATAL_ERROR "MOZARD_FUZZ needs clang (libFuzzer) and MOZARD_SANITIZE=ON: use `make fuzz`")
  endif()
  # Coverage instrumentation for libFuzzer in every library; the fuzz_* executables link the
  # fuzzer's main (tests/fuzz/CMakeLists.txt).
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(MOZARD_NATIVE)
  add_compile_options(-march=native)
endif()

list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(MozardWarnings)
include(MozardCommands)
include(MozardPlugins)

# ---- dependencies (Debian 12 packages; scripts/setup.sh installs them) ---------------------------
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(PostgreSQL REQUIRED)  # libpq: the map store's PostgreSQL/PostGIS backend
find_package(Threads REQUIRED)

set(MOZARD_SHARED_DIR "${PROJECT_SOURCE_DIR}/../shared" CACHE PATH "The shared folder with data/ (real KITTI data)")

if(MOZARD_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(MozardTesting)
endif()
if(MOZARD_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

# ---- modules, in dependency order ------------------------------------------------------------------
# proto-free-api (Eigen only) <- core (config, session format) <- mapdb <- server / plugins <- tools
foreach(dir proto-free-api core mapdb sim eval server plugins tools tests)
  if(EXISTS ${PROJECT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
# The benchmarks are not part of the default build (a clean build stays within its budget,
# docs/benchmarks.md "Clean build"): `cmake --build build --target benchmarks` or `make bench`.
if(MOZARD_BUILD_BENCHMARKS AND EXISTS ${PROJECT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_custom_target(benchmarks)
  add_subdirectory(bench EXCLUDE_FROM_ALL)
endif()
