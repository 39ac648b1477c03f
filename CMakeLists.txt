cmake_minimum_required(VERSION 3.18)
project(sparsenvs VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(SPARSENVS_BUILD_TESTS "Build the unit tests" ON)
option(SPARSENVS_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
# Unity build: each target's files are compiled in batches of up to 16 as one translation unit.
# Parsing LibTorch's headers costs more than compiling our code (syntax-only is ~80 % of a model
# file's compile), so once per batch instead of once per file: the model library built in 31 s
# instead of 105 s, the whole tree in 508 s instead of 621 s (-j2, one build after the other in
# fresh folders). Turn it off for quicker rebuilds of a single file while developing.
option(SPARSENVS_UNITY_BUILD "Compile each target's files in batches (unity build)" ON)
if(SPARSENVS_UNITY_BUILD)
  set(CMAKE_UNITY_BUILD ON)
  set(CMAKE_UNITY_BUILD_BATCH_SIZE 16)
endif()

# Our own code is compiled with warnings on; third-party headers are included as SYSTEM.
set(SPARSENVS_WARNINGS -Wall -Wextra -Wpedantic -Wno-unused-parameter)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  list(APPEND SPARSENVS_WARNINGS -Wshadow=local)
endif()
if(SPARSENVS_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  # GCC 12 reports false maybe-uninitialized warnings inside libstdc++ under ASan.
  list(APPEND SPARSENVS_WARNINGS -Wno-maybe-uninitialized)
  add_link_options(-fsanitize=address,undefined)
endif()

function(sparsenvs_library name)
  add_library(${name} ${ARGN})
  target_compile_options(${name} PRIVATE ${SPARSENVS_WARNINGS})
endfunction()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(nlohmann_json 3 REQUIRED)

# The parsers' fuzz harnesses only (tests/fuzz, scripts/fuzz.sh): clang's libFuzzer with
# AddressSanitizer and UndefinedBehaviorSanitizer over io/ and the furniture readers, which need no
# LibTorch. The ordinary build replays the same harnesses' corpus in tests/fuzz/corpus_replay_test.cc.
option(SPARSENVS_FUZZ "Build only the parsers' libFuzzer harnesses (clang)" OFF)
if(SPARSENVS_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SPARSENVS_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  set(CMAKE_UNITY_BUILD OFF)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
  find_package(assimp REQUIRED)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(EXIV2 REQUIRED IMPORTED_TARGET exiv2)
  pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)
  configure_file(${CMAKE_SOURCE_DIR}/io/version.h.in ${CMAKE_BINARY_DIR}/generated/sparsenvs/version.h)
  add_subdirectory(io)
  add_subdirectory(pipeline/datagen)
  add_subdirectory(tests/fuzz)
  return()
endif()

find_package(Boost REQUIRED COMPONENTS program_options)
find_package(Torch REQUIRED)
# at::parallel_for is a header template: with LibTorch's OpenMP backend it runs in parallel only in
# code compiled with -fopenmp; without it, our own kernels (model/small_attention.cc,
# model/bilinear.cc) and the render's tiles ran on one thread.
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(Ceres REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(assimp REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(EXIV2 REQUIRED IMPORTED_TARGET exiv2)
# libzip's own CMake package needs the zip tools installed; its pkg-config file does not.
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)

# The default weights every command renders with (relative to the source tree), and where
# `cmake --install` puts them (relative to the prefix): pipeline/render/weights.h reads both, and so
# does the install rule (pipeline/cli/CMakeLists.txt).
set(SPARSENVS_DEFAULT_WEIGHTS "examples/weights/default/pixels400_schedule.ckpt")
set(SPARSENVS_INSTALLED_WEIGHTS_DIR "share/sparsenvs/weights")

configure_file(${CMAKE_SOURCE_DIR}/io/version.h.in ${CMAKE_BINARY_DIR}/generated/sparsenvs/version.h)

add_subdirectory(io)
add_subdirectory(model)
add_subdirectory(pipeline)

if(SPARSENVS_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()

# `cpack` in the build folder makes a .deb: the installed files (bin/, share/sparsenvs/), depending
# on the shared libraries' Debian packages (dpkg-shlibdeps) and on the programs it runs.
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME sparsenvs)
set(CPACK_PACKAGE_CONTACT "sparsenvs developers")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "novel views of a scene from 2-3 photos (COLMAP + a generalizable neural renderer)")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# colmap and ffmpeg are run as programs; OpenBLAS is bound first at link time (model/CMakeLists.txt).
set(CPACK_DEBIAN_PACKAGE_DEPENDS "colmap, ffmpeg, libopenblas0-pthread")
include(CPack)
