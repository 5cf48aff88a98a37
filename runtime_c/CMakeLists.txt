# C runtime: the controller library on the generated model, its tools and tests.
#   host:  cmake -S runtime_c -B build/runtime_c/host && cmake --build build/runtime_c/host
#   myRIO: cmake -S runtime_c -B build/runtime_c/myrio \
#            -DCMAKE_TOOLCHAIN_FILE=runtime_c/cmake/myrio-toolchain.cmake
cmake_minimum_required(VERSION 3.16)
project(stewart_controller VERSION 1.0 LANGUAGES C)

option(STEWART_SANITIZE "Build with -fsanitize=address,undefined" OFF)
option(STEWART_BUILD_TESTS "Build the unit tests and register them with ctest" ON)
set(STEWART_GENERATED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../generated" CACHE PATH
    "Folder of the generated model code (stewart.c, stewart.h, stewart_params.h)")

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
# Release: no -march=native, no -ffast-math, and no multiply-add contraction,
# so that the host and the ARM build round identically.
set(STEWART_OPT_FLAGS "-O3" CACHE STRING "Optimization flags of the Release build")
set(CMAKE_C_FLAGS_RELEASE "${STEWART_OPT_FLAGS} -DNDEBUG")
add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Werror -ffp-contract=off)
if(STEWART_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

foreach(f stewart.c stewart.h stewart_params.h)
  if(NOT EXISTS "${STEWART_GENERATED_DIR}/${f}")
    message(FATAL_ERROR "${STEWART_GENERATED_DIR}/${f} is missing: run `python -m modelgen generate`")
  endif()
endforeach()

# CasADi's generated functions keep unused arguments (mem, iw) in their
# signatures, and its inlined ldl solve declares a local w beside the work
# argument w: the two warnings are off for that file only.
set_source_files_properties("${STEWART_GENERATED_DIR}/stewart.c" PROPERTIES
                            COMPILE_OPTIONS "-Wno-unused-parameter;-Wno-shadow")
set(STEWART_SOURCES src/stewart_controller.c
                    "${STEWART_GENERATED_DIR}/stewart.c")

add_library(stewart_objects OBJECT ${STEWART_SOURCES})
target_include_directories(stewart_objects PUBLIC include "${STEWART_GENERATED_DIR}" PRIVATE src)

add_library(stewart_controller SHARED $<TARGET_OBJECTS:stewart_objects>)
add_library(stewart_controller_static STATIC $<TARGET_OBJECTS:stewart_objects>)
set_target_properties(stewart_controller_static PROPERTIES OUTPUT_NAME stewart_controller)
foreach(t stewart_controller stewart_controller_static)
  target_include_directories(${t} PUBLIC include "${STEWART_GENERATED_DIR}")
  target_link_libraries(${t} PUBLIC m)
endforeach()
set_target_properties(stewart_controller PROPERTIES VERSION ${PROJECT_VERSION}
                      SOVERSION ${PROJECT_VERSION_MAJOR})

add_executable(stewart_replay tools/stewart_replay.c)
target_link_libraries(stewart_replay PRIVATE stewart_controller_static)

add_executable(stewart_bench bench/bench_step.c)
target_link_libraries(stewart_bench PRIVATE stewart_controller_static)

# On the target the tools link statically: they then run on any NI Linux
# Real-Time image (and under qemu-arm without a sysroot), and the benchmark's
# instruction count can be split by symbol into controller and C library.
if(CMAKE_CROSSCOMPILING)
  target_link_options(stewart_replay PRIVATE -static)
  target_link_options(stewart_bench PRIVATE -static)
endif()

add_executable(stewart_hover_example examples/hover.c)
target_link_libraries(stewart_hover_example PRIVATE stewart_controller)

if(STEWART_BUILD_TESTS)
  enable_testing()
  foreach(t test_linalg test_controller)
    add_executable(${t} tests/${t}.c)
    target_include_directories(${t} PRIVATE src)
    target_link_libraries(${t} PRIVATE stewart_controller_static)
    add_test(NAME ${t} COMMAND ${t})
  endforeach()
  add_test(NAME hover_example COMMAND stewart_hover_example)
endif()

install(TARGETS stewart_controller stewart_controller_static stewart_replay)
install(FILES include/stewart_controller.h "${STEWART_GENERATED_DIR}/stewart.h"
              "${STEWART_GENERATED_DIR}/stewart_params.h" DESTINATION include)
