cmake_minimum_required(VERSION 3.25)
project(ccmpd VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(CCMPD_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(CCMPD_TESTS "Build the test suite" ON)
option(CCMPD_BENCH "Build the benchmarks" ON)
option(CCMPD_FUZZ "Build the libFuzzer targets (clang only)" OFF)

add_compile_options(-Wall -Wextra)
# GCC 12 reports -Wrestrict false positives inside libstdc++ string code (GCC bug 105329).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  add_compile_options(-Wno-restrict)
endif()
if(CCMPD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "CCMPD_FUZZ needs clang (libFuzzer): configure with CXX=clang++ CC=clang")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(CCMPD_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(nlohmann_json 3.10 REQUIRED)
find_package(muparser REQUIRED)
find_package(CLI11 REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP)
find_package(PkgConfig REQUIRED)

# The code version stored in every result: project version plus the git commit when known.
execute_process(COMMAND git rev-parse --short=12 HEAD
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} OUTPUT_VARIABLE CCMPD_GIT_SHA
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT CCMPD_GIT_SHA)
  set(CCMPD_GIT_SHA "unknown")
endif()
set(CCMPD_CODE_VERSION "${PROJECT_VERSION}+${CCMPD_GIT_SHA}")
# A commit or a checkout moves HEAD: configure again, so that a build never stamps its results with
# an older commit (it did: results of an incremental build named the commit of its last configure).
execute_process(COMMAND git rev-parse --absolute-git-dir
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} OUTPUT_VARIABLE CCMPD_GIT_DIR
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
execute_process(COMMAND git symbolic-ref -q HEAD
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} OUTPUT_VARIABLE CCMPD_GIT_REF
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
foreach(ccmpd_git_file "HEAD" "${CCMPD_GIT_REF}")
  if(CCMPD_GIT_DIR AND ccmpd_git_file AND EXISTS "${CCMPD_GIT_DIR}/${ccmpd_git_file}")
    set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${CCMPD_GIT_DIR}/${ccmpd_git_file}")
  endif()
endforeach()

# The JSON Schema is embedded so that the binary validates specs wherever it runs.
file(READ ${CMAKE_SOURCE_DIR}/schemas/spec.schema.json CCMPD_SPEC_SCHEMA_TEXT)
configure_file(${CMAKE_SOURCE_DIR}/solver/spec/generated.hpp.in ${CMAKE_BINARY_DIR}/generated/ccmpd_generated.hpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/schemas/spec.schema.json)

add_subdirectory(solver)
add_subdirectory(server)
add_subdirectory(cli)

if(CCMPD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(CCMPD_BENCH)
  add_subdirectory(bench)
endif()
if(CCMPD_FUZZ)
  add_subdirectory(fuzz)
endif()
