# C runtime: the controller library on the generated model, its tools and tests.
#   host:  cmake -S runtime_c -B build/runtime_c/host && cmake --build build/runtime_c/host
#   myRIO: cmake -S runtime_c -B build/runtime_c/myrio \
#            -DCMAKE_TOOLCHAIN_FILE="$PWD/runtime_c/cmake/myrio-toolchain.cmake"
#          [-DMYRIO_C_SUPPORT_DIR=/path/to/NI/C/Support/source]   (the myrio I/O backend)
#   install: cmake --install build/runtime_c/host --prefix DIR   (see README.md)
cmake_minimum_required(VERSION 3.16)
# VERSION's major is the API version and the soname's: the header's
# STEWART_CONTROLLER_API_VERSION, read from it
file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/include/stewart/stewart_controller.h" STEWART_API_LINE
     REGEX "^#define STEWART_CONTROLLER_API_VERSION [0-9]+$")
string(REGEX REPLACE "^#define STEWART_CONTROLLER_API_VERSION " "" STEWART_API_VERSION
       "${STEWART_API_LINE}")
project(stewart_controller VERSION ${STEWART_API_VERSION}.0 LANGUAGES C)

option(STEWART_SANITIZE "Build with -fsanitize=address,undefined" OFF)
option(STEWART_BUILD_TESTS "Build the unit tests and register them with ctest" ON)
set(STEWART_GENERATED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../generated" CACHE PATH
    "Folder of the generated model code (stewart_ctrl_model.c, stewart.c, stewart_params.h, ...)")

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

foreach(f stewart_ctrl_model.c stewart_ctrl_model.h stewart.c stewart.h
        stewart_params.h stewart_contracts.h stewart_board_contracts.h stewart_sensors.h)
  if(NOT EXISTS "${STEWART_GENERATED_DIR}/${f}")
    message(FATAL_ERROR "${STEWART_GENERATED_DIR}/${f} is missing: run `python -m modelgen generate`")
  endif()
endforeach()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# The public headers as consumers see them, <stewart/...>: the generated
# stewart_params.h and stewart_contracts.h are copied beside the API header
# (configure_file reruns CMake when they change), so that CasADi's stewart.h
# stays private.
set(STEWART_PUBLIC_INCLUDE "${CMAKE_CURRENT_BINARY_DIR}/include")
foreach(f stewart_params.h stewart_contracts.h)
  configure_file("${STEWART_GENERATED_DIR}/${f}" "${STEWART_PUBLIC_INCLUDE}/stewart/${f}" COPYONLY)
endforeach()
file(STRINGS "${STEWART_GENERATED_DIR}/stewart_params.h" STEWART_PARAMS_SHA256
     REGEX "^#define STEWART_PARAMS_SHA256 ")
string(REGEX REPLACE ".*\"([0-9a-f]+)\".*" "\\1" STEWART_PARAMS_SHA256 "${STEWART_PARAMS_SHA256}")

# The generated code is three files (modelgen/codegen.py): the functions the
# controller calls, stewart_ctrl_model.c (9,100 lines), the Python controller's
# fast estimator, stewart_fast.c (58,000 lines of straight-line code that does
# not depend on the parameters' values), and the others, stewart.c (43,000
# lines: the plant, the simulated sensors and drives, the Python runtime's
# other functions). Each is compiled once per build, into an object library:
# stewart_controller_generated_objects, the only generated code of the
# controller libraries (stewart_controller, stewart_controller_static: the
# myRIO's), stewart_generated_objects, which stewart_model_static adds for the
# C loop, the board program, the tools and tests, and stewart_model (the Python
# runtime's library of the generated functions) links beside it, and
# stewart_fast_generated_objects, only for stewart_fast (the Python runtime's
# library of the fast estimator, which it builds once per machine for every
# parameter file whose stewart_fast.c is the same: runtime_py.native.compiled).
# CasADi's generated functions keep unused arguments (mem, iw) in their
# signatures, and its inlined ldl solve declares a local w beside the work
# argument w: the two warnings are off for those files only. One object per
# function and data item, hidden except CasADi's entry points
# (GCC_HASCLASSVISIBILITY: CASADI_SYMBOL_EXPORT is visibility("default")),
# which stewart_model exports and the controller's export map hides.
# With a compiler launcher (CMAKE_C_COMPILER_LAUNCHER=ccache, CCACHE_BASEDIR a
# parent of the build folders; the test suite sets both) each is compiled from a
# copy in the build folder (configure_file reruns CMake when it changes): its
# path relative to the folder the compiler runs in is then the same in every
# build folder, and the cache compiles it once for every folder whose copy
# differs at most in its comments: variants of the parameters that change
# constants only (latencies, limits, noise). Zig's own cache keys on the
# source's path: the myRIO's zig builds compile the files where they are, and so
# share one compile among the build folders of one generated folder.
set(STEWART_GENERATED_TARGETS stewart_controller_generated_objects stewart_generated_objects
    stewart_fast_generated_objects)
foreach(_stewart_gen stewart_ctrl_model stewart stewart_fast)
  set(_stewart_src "${STEWART_GENERATED_DIR}/${_stewart_gen}.c")
  if(CMAKE_C_COMPILER_LAUNCHER AND NOT MYRIO_COMPILER STREQUAL "zig")
    set(_stewart_src "${CMAKE_CURRENT_BINARY_DIR}/generated/${_stewart_gen}.c")
    configure_file("${STEWART_GENERATED_DIR}/${_stewart_gen}.c" "${_stewart_src}" COPYONLY)
  endif()
  list(APPEND STEWART_GENERATED_SOURCES "${_stewart_src}")
endforeach()
list(GET STEWART_GENERATED_SOURCES 0 _stewart_src)
add_library(stewart_controller_generated_objects OBJECT "${_stewart_src}")
list(GET STEWART_GENERATED_SOURCES 1 _stewart_src)
add_library(stewart_generated_objects OBJECT "${_stewart_src}")
list(GET STEWART_GENERATED_SOURCES 2 _stewart_src)
add_library(stewart_fast_generated_objects OBJECT EXCLUDE_FROM_ALL "${_stewart_src}")
foreach(t ${STEWART_GENERATED_TARGETS})
  set_target_properties(${t} PROPERTIES C_VISIBILITY_PRESET hidden)
  target_compile_definitions(${t} PRIVATE GCC_HASCLASSVISIBILITY)
  target_compile_options(${t} PRIVATE -ffunction-sections -fdata-sections
                         -Wno-unused-parameter -Wno-shadow)
endforeach()
# GCC's loop and SLP vectorizers are off for these files (STEWART_VECTORIZE_GENERATED):
# on its straight-line expressions they take over 80 % of its -O3 compile time
# (minutes for each build folder) for no fewer instructions in a control step;
# they never change a result (no reassociation without -ffast-math).
# Sanitized (STEWART_SANITIZE), the generated code keeps AddressSanitizer and
# UBSan's arithmetic checks but not UBSan's four pointer checks (alignment, null,
# pointer-overflow, object-size): on its 43,000 lines of array reads they took
# 85 % of the sanitized build's compile (the one stewart.c then: 63 s of CPU with them, 9 s
# without, GCC 12), and what they would report there AddressSanitizer reports
# as well (an access outside its object, a bad address). The code written by
# hand keeps every check.
if(STEWART_SANITIZE)
  foreach(t ${STEWART_GENERATED_TARGETS})
    target_compile_options(${t} PRIVATE -fno-sanitize=alignment,null,pointer-overflow,object-size)
  endforeach()
endif()
option(STEWART_VECTORIZE_GENERATED "GCC's vectorizers on the generated code" OFF)
if(CMAKE_C_COMPILER_ID STREQUAL "GNU" AND NOT STEWART_VECTORIZE_GENERATED)
  foreach(t ${STEWART_GENERATED_TARGETS})
    target_compile_options(${t} PRIVATE -fno-tree-loop-vectorize -fno-tree-slp-vectorize)
  endforeach()
endif()

# The generated code's optimization (empty: the release flags). A host build
# with GCC compiles it at -O1: its straight-line expressions gain almost
# nothing from more (the host control step is 67,461 instructions with -O1,
# 67,200 with -O2, 67,197 with -O3: callgrind, runtime_py.bench_c), and -O1
# compiles it three times faster (7.7 s against 23.8 s, GCC 12, this project's
# 2-core machine), which every parameter change and every build folder pays.
# Cross builds keep the release flags: the myRIO's zig (clang compiles it in
# 13 s at any level) and Debian gcc's ARM build, whose instruction count
# stands for the board's step. -O1 changes no result: there is no
# reassociation or contraction (-ffp-contract=off) at any level.
set(_stewart_generated_opt "")
if(CMAKE_C_COMPILER_ID STREQUAL "GNU" AND NOT CMAKE_CROSSCOMPILING)
  set(_stewart_generated_opt "-O1")
endif()
set(STEWART_GENERATED_OPT_FLAGS "${_stewart_generated_opt}" CACHE STRING
    "Optimization flags of the generated code (empty: STEWART_OPT_FLAGS)")
if(STEWART_GENERATED_OPT_FLAGS)
  separate_arguments(_stewart_generated_opt UNIX_COMMAND "${STEWART_GENERATED_OPT_FLAGS}")
  foreach(t ${STEWART_GENERATED_TARGETS})
    target_compile_options(${t} PRIVATE ${_stewart_generated_opt})
  endforeach()
endif()

# Flags added to the code written by hand only, to every target from here on
# (the generated code's objects above are the one target without them): `-g`
# for `runtime_py bench-c --arm-profile`, whose generated code then compiles
# exactly as in the release build, so that through ccache the two builds
# compile it once (with -g its debug information took over half a minute more).
set(STEWART_HAND_CODE_FLAGS "" CACHE STRING
    "Flags added to the code written by hand, not the generated code (-g for a profile)")
if(STEWART_HAND_CODE_FLAGS)
  separate_arguments(_stewart_hand_flags UNIX_COMMAND "${STEWART_HAND_CODE_FLAGS}")
  add_compile_options(${_stewart_hand_flags})
endif()

# The controller, hidden unless marked STEWART_API, on the controller's
# generated functions alone (stewart_ctrl_model.c; tests/test_builds.py
# checks that the static library holds no other): the shared library's linker
# drops what the controller does not call (--gc-sections), and exports the API
# alone (cmake/stewart_controller.map).
add_library(stewart_objects OBJECT src/controller/api.c src/controller/ekf.c src/controller/law.c)
set_target_properties(stewart_objects PROPERTIES C_VISIBILITY_PRESET hidden)
target_compile_options(stewart_objects PRIVATE -ffunction-sections -fdata-sections)
target_include_directories(stewart_objects
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>"
         "$<BUILD_INTERFACE:${STEWART_PUBLIC_INCLUDE}>"
  PRIVATE src/controller "${STEWART_GENERATED_DIR}")
set(STEWART_OBJECTS $<TARGET_OBJECTS:stewart_objects>
    $<TARGET_OBJECTS:stewart_controller_generated_objects>)

add_library(stewart_controller SHARED ${STEWART_OBJECTS})
add_library(stewart_controller_static STATIC ${STEWART_OBJECTS})
set(STEWART_EXPORT_MAP "${CMAKE_CURRENT_SOURCE_DIR}/cmake/stewart_controller.map")
target_link_options(stewart_controller PRIVATE -Wl,--gc-sections
                    "-Wl,--version-script=${STEWART_EXPORT_MAP}")
set_target_properties(stewart_controller PROPERTIES LINK_DEPENDS "${STEWART_EXPORT_MAP}")
target_link_libraries(stewart_controller PRIVATE m)
target_link_libraries(stewart_controller_static PUBLIC m)
foreach(t stewart_controller stewart_controller_static)
  target_include_directories(${t} PUBLIC
    "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>"
    "$<BUILD_INTERFACE:${STEWART_PUBLIC_INCLUDE}>"
    "$<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>")
endforeach()
set_target_properties(stewart_controller PROPERTIES VERSION ${PROJECT_VERSION}
                      SOVERSION ${PROJECT_VERSION_MAJOR} EXPORT_NAME controller)
set_target_properties(stewart_controller_static PROPERTIES OUTPUT_NAME stewart_controller
                      EXPORT_NAME controller_static)
# The same names as the installed package's, for add_subdirectory(runtime_c).
add_library(stewart::controller ALIAS stewart_controller)
add_library(stewart::controller_static ALIAS stewart_controller_static)

# The Python runtime's library (runtime_py.compiled.build_library): every
# generated function, exported, from the same objects; built on demand only.
add_library(stewart_model SHARED EXCLUDE_FROM_ALL
            $<TARGET_OBJECTS:stewart_controller_generated_objects>
            $<TARGET_OBJECTS:stewart_generated_objects>)
target_link_libraries(stewart_model PRIVATE m)
# The Python runtime's library of the fast estimator (stewart_fast.c alone).
add_library(stewart_fast SHARED EXCLUDE_FROM_ALL
            $<TARGET_OBJECTS:stewart_fast_generated_objects>)
target_link_libraries(stewart_fast PRIVATE m)

# The other generated functions (stewart.c) on top of the static controller
# library: what the C loop, the board program (its simulated I/O), the
# benchmark and the tests link, who call generated functions the controller
# does not (stewart_measurement, stewart_plant_step, ...). Not installed.
# With it, the model API (src/model/stewart_model.h: kinematics, the drive's
# inverse model, the plant and its sensors), the one way the C loop and the
# board program reach the generated model; CasADi's stewart.h stays private to it.
add_library(stewart_model_static STATIC src/model/stewart_model.c
            $<TARGET_OBJECTS:stewart_generated_objects>)
target_include_directories(stewart_model_static PUBLIC src/model PRIVATE "${STEWART_GENERATED_DIR}")
target_link_libraries(stewart_model_static PUBLIC stewart_controller_static m)

# The replay tool needs the controller alone; the benchmark and the tests call
# a generated function (stewart_measurement) themselves.
add_executable(stewart_replay tools/stewart_replay.c)
target_link_libraries(stewart_replay PRIVATE stewart_controller_static)

add_executable(stewart_bench bench/bench_step.c)
target_include_directories(stewart_bench PRIVATE src/controller "${STEWART_GENERATED_DIR}")
target_link_libraries(stewart_bench PRIVATE stewart_model_static)

# On the target the tools link statically where the toolchain can (gcc: they
# then run on any NI Linux Real-Time image and under qemu-arm without a sysroot,
# and the benchmark's instruction count can be split by symbol into controller
# and C library); the myRIO toolchain's zig cannot link glibc statically and
# sets STEWART_STATIC_TOOLS OFF (cmake/myrio-toolchain.cmake).
if(NOT DEFINED STEWART_STATIC_TOOLS)
  set(STEWART_STATIC_TOOLS ${CMAKE_CROSSCOMPILING})
endif()
if(STEWART_STATIC_TOOLS)
  target_link_options(stewart_replay PRIVATE -static)
  target_link_options(stewart_bench PRIVATE -static)
endif()

add_executable(stewart_hover_example examples/hover.c)
target_link_libraries(stewart_hover_example PRIVATE stewart::controller m)

# ctest: the tests are defined in tests/ (below); enabled before the
# subfolders, so that CMake rewrites each folder's test file (a build folder
# configured before the tests moved to tests/ would keep its old entries)
if(STEWART_BUILD_TESTS)
  enable_testing()
endif()

# libstewart_sim: the closed loop in C (runtime_c/src/sim/; docs/guides/simulation.md: "The closed loop in C"),
# built into the build folder's sim/
add_subdirectory(src/sim sim)

# The board program's myrio I/O backend (NI's C Support for myRIO with
# -DMYRIO_C_SUPPORT_DIR=..., else only its test against a fake of NI's API)
include(apps/board/io/myrio/myrio.cmake)

# The board program stewart_board (runtime_c/apps/board/; docs/guides/board.md),
# built into the build folder's board/
option(STEWART_BUILD_BOARD "Build the board program stewart_board and its tests" ON)
if(STEWART_BUILD_BOARD)
  add_subdirectory(apps/board board)
endif()

# The C unit tests (runtime_c/tests/, as the sources: controller/, sim/,
# board/; ctest), in the build folder's tests/
if(STEWART_BUILD_TESTS)
  add_subdirectory(tests)
endif()

# Installed: the libraries, <stewart/stewart_controller.h>,
# <stewart/stewart_params.h> and <stewart/stewart_contracts.h>, a CMake package (find_package(stewart_controller)
# -> stewart::controller, stewart::controller_static), a relocatable
# pkg-config file, and stewart_replay.
set(STEWART_CMAKE_DIR "${CMAKE_INSTALL_LIBDIR}/cmake/stewart_controller")
install(TARGETS stewart_controller stewart_controller_static EXPORT stewart_controller_targets
        ARCHIVE DESTINATION "${CMAKE_INSTALL_LIBDIR}"
        LIBRARY DESTINATION "${CMAKE_INSTALL_LIBDIR}"
        RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
install(TARGETS stewart_replay RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
install(FILES include/stewart/stewart_controller.h
              "${STEWART_PUBLIC_INCLUDE}/stewart/stewart_params.h"
              "${STEWART_PUBLIC_INCLUDE}/stewart/stewart_contracts.h"
        DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}/stewart")
install(EXPORT stewart_controller_targets NAMESPACE stewart::
        FILE stewart_controllerTargets.cmake DESTINATION "${STEWART_CMAKE_DIR}")
configure_package_config_file(cmake/stewart_controllerConfig.cmake.in
  "${CMAKE_CURRENT_BINARY_DIR}/stewart_controllerConfig.cmake"
  INSTALL_DESTINATION "${STEWART_CMAKE_DIR}")
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/stewart_controllerConfigVersion.cmake"
  COMPATIBILITY SameMajorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/stewart_controllerConfig.cmake"
              "${CMAKE_CURRENT_BINARY_DIR}/stewart_controllerConfigVersion.cmake"
        DESTINATION "${STEWART_CMAKE_DIR}")
file(RELATIVE_PATH STEWART_PC_PREFIX_FROM_PCDIR "/p/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/p")
string(REGEX REPLACE "/$" "" STEWART_PC_PREFIX_FROM_PCDIR "${STEWART_PC_PREFIX_FROM_PCDIR}")
configure_file(cmake/stewart_controller.pc.in
               "${CMAKE_CURRENT_BINARY_DIR}/stewart_controller.pc" @ONLY)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/stewart_controller.pc"
        DESTINATION "${CMAKE_INSTALL_LIBDIR}/pkgconfig")
