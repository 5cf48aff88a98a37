# Cross-compiling for the NI myRIO-1900 (Xilinx Zynq-7010: ARM Cortex-A9 with
# VFPv3, NI Linux Real-Time with glibc 2.24, soft-float calling convention with
# hardware FP):
#   apt-get install gcc-arm-linux-gnueabi qemu-user     # qemu-arm and its -L sysroot
#   pip install ziglang==0.17.1                          # (constraints.txt)
#   cmake -S runtime_c -B build/runtime_c/myrio \
#         -DCMAKE_TOOLCHAIN_FILE="$PWD/runtime_c/cmake/myrio-toolchain.cmake"
#   cmake --build build/runtime_c/myrio && ctest --test-dir build/runtime_c/myrio
# (an absolute path: CMake resolves a relative one against the build folder).
# ctest then runs the ARM test programs under qemu-arm.
#
# The compiler (MYRIO_COMPILER):
#   zig (default)  Zig's C compiler (clang) with -target arm-linux-gnueabi.2.24:
#                  it links against Zig's stubs of glibc 2.24, so no program or
#                  library needs a symbol version newer than NI Linux RT's
#                  (Debian's cross gcc links against glibc 2.36 and needs
#                  GLIBC_2.34). Zig cannot link glibc statically: every
#                  program links dynamically. Found as -DMYRIO_ZIG=<zig> or
#                  `zig` on PATH, else `<MYRIO_PYTHON> -m ziglang` (PyPI
#                  ziglang); its caches go to MYRIO_ZIG_CACHE_DIR (default:
#                  the build folder's zig-cache).
#   gcc            ${MYRIO_TRIPLE}-gcc: Debian's arm-linux-gnueabi-gcc (a
#                  generic ARM build; its programs need glibc 2.34, so not for
#                  NI Linux RT; the tools link statically), or NI's own
#                  toolchain (GNU C & C++ Compile Tools for ARMv7, glibc 2.24;
#                  unverified here), its bin folder on PATH:
#                    -DMYRIO_COMPILER=gcc -DMYRIO_TRIPLE=arm-nilrt-linux-gnueabi
#                    -DMYRIO_SYSROOT=<tools>/sysroots/cortexa9-vfpv3-nilrt-linux-gnueabi
#                    -DMYRIO_USE_SYSROOT=ON
# Either way: -mcpu=cortex-a9, VFPv3, -mfloat-abi=softfp.
#
# The check (tests/test_glibc_versions.py) of what a board program needs:
#   readelf -V <file>   no GLIBC_ version above 2.24, no GLIBCXX
#   readelf -A <file>   Tag_CPU_arch: v7, Tag_FP_arch: VFPv3, no Tag_ABI_VFP_args
#                       (the VFP-argument tag would mean hard-float calls)
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR arm)
# the compiler checks (try_compile) see the same choices as the project
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES MYRIO_COMPILER MYRIO_TRIPLE MYRIO_SYSROOT
     MYRIO_USE_SYSROOT MYRIO_ZIG MYRIO_PYTHON MYRIO_ZIG_DIR MYRIO_ZIG_CACHE_DIR MYRIO_LIBGCC)

set(MYRIO_COMPILER zig CACHE STRING "The myRIO's C compiler: zig (glibc 2.24) or gcc (MYRIO_TRIPLE-gcc)")
set(MYRIO_TRIPLE arm-linux-gnueabi CACHE STRING "Cross toolchain prefix (MYRIO_COMPILER=gcc)")
set(MYRIO_SYSROOT /usr/${MYRIO_TRIPLE} CACHE PATH "Target libraries (for qemu-arm -L)")
option(MYRIO_USE_SYSROOT "Compile and link against MYRIO_SYSROOT (--sysroot), as NI's toolchain needs" OFF)
if(NOT EXISTS "${MYRIO_SYSROOT}/lib")
  message(FATAL_ERROR "MYRIO_SYSROOT=${MYRIO_SYSROOT} has no lib folder: give the target's "
                      "sysroot (NI's: <tools>/sysroots/cortexa9-vfpv3-nilrt-linux-gnueabi; "
                      "Debian's: apt-get install gcc-arm-linux-gnueabi)")
endif()
set(_myrio_flags "-mcpu=cortex-a9 -mfpu=vfpv3 -mfloat-abi=softfp")

if(MYRIO_COMPILER STREQUAL "gcc")
  find_program(MYRIO_CC ${MYRIO_TRIPLE}-gcc)
  if(NOT MYRIO_CC)
    message(FATAL_ERROR "${MYRIO_TRIPLE}-gcc not found: apt-get install gcc-${MYRIO_TRIPLE}")
  endif()
  set(CMAKE_C_COMPILER ${MYRIO_CC})
  if(MYRIO_USE_SYSROOT)
    set(CMAKE_SYSROOT ${MYRIO_SYSROOT})
  endif()
  # the tools and tests link statically (see runtime_c/CMakeLists.txt)
  set(STEWART_STATIC_TOOLS ON)
elseif(MYRIO_COMPILER STREQUAL "zig")
  # the zig command: a zig executable, or Python's ziglang module
  set(MYRIO_ZIG "" CACHE FILEPATH "zig executable (empty: zig on PATH, else MYRIO_PYTHON -m ziglang)")
  set(MYRIO_PYTHON "" CACHE FILEPATH "Python with the ziglang package (empty: python3 on PATH)")
  if(NOT MYRIO_ZIG)
    find_program(_myrio_zig_on_path zig)
    if(_myrio_zig_on_path)
      set(MYRIO_ZIG ${_myrio_zig_on_path})
    endif()
  endif()
  if(MYRIO_ZIG)
    set(_zig "\"${MYRIO_ZIG}\"")
    set(_zig_check ${MYRIO_ZIG} version)
  else()
    set(_py ${MYRIO_PYTHON})
    if(NOT _py)
      find_program(_py python3)
    endif()
    set(_zig "\"${_py}\" -m ziglang")
    set(_zig_check ${_py} -m ziglang version)
  endif()
  execute_process(COMMAND ${_zig_check} RESULT_VARIABLE _rc OUTPUT_VARIABLE _zig_version
                  ERROR_QUIET OUTPUT_STRIP_TRAILING_WHITESPACE)
  if(NOT _rc EQUAL 0)
    message(FATAL_ERROR "zig not found (${_zig_check} failed): pip install ziglang==0.17.1, "
                        "or -DMYRIO_ZIG=<zig>, or -DMYRIO_COMPILER=gcc (not for NI Linux RT)")
  endif()
  # CMAKE_C_COMPILER is one program: small scripts in the build folder call
  # `zig cc` / `zig ar` / `zig ranlib` with the target and Zig's caches
  if(NOT MYRIO_ZIG_DIR)
    set(MYRIO_ZIG_DIR "${CMAKE_BINARY_DIR}/myrio-zig" CACHE INTERNAL "")
  endif()
  if(NOT MYRIO_ZIG_CACHE_DIR)
    set(MYRIO_ZIG_CACHE_DIR "${CMAKE_BINARY_DIR}/zig-cache" CACHE PATH "Zig's cache folder")
  endif()
  foreach(_tool cc ar ranlib)
    set(_args "")
    if(_tool STREQUAL "cc")
      set(_args "-target arm-linux-gnueabi.2.24 ")
    endif()
    file(WRITE "${MYRIO_ZIG_DIR}/${_tool}.new"
         "#!/bin/sh\n# generated by runtime_c/cmake/myrio-toolchain.cmake (zig ${_zig_version})\n"
         "ZIG_GLOBAL_CACHE_DIR=\"${MYRIO_ZIG_CACHE_DIR}\" ZIG_LOCAL_CACHE_DIR=\"${MYRIO_ZIG_CACHE_DIR}\" "
         "exec ${_zig} ${_tool} ${_args}\"$@\"\n")
    file(CHMOD "${MYRIO_ZIG_DIR}/${_tool}.new" PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE
         GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
    # replaced only when it changed: the compiler's time stamp stays
    file(COPY_FILE "${MYRIO_ZIG_DIR}/${_tool}.new" "${MYRIO_ZIG_DIR}/${_tool}" ONLY_IF_DIFFERENT)
  endforeach()
  set(CMAKE_C_COMPILER "${MYRIO_ZIG_DIR}/cc")
  set(CMAKE_AR "${MYRIO_ZIG_DIR}/ar" CACHE FILEPATH "" FORCE)
  set(CMAKE_RANLIB "${MYRIO_ZIG_DIR}/ranlib" CACHE FILEPATH "" FORCE)
  # zig's CPU name for the same Cortex-A9 with VFPv3 (it has no -mfpu)
  set(_myrio_flags "-mcpu=cortex_a9+vfp3 -mfloat-abi=softfp -fno-unwind-tables -fno-asynchronous-unwind-tables")
  # Zig's compiler_rt is one object that also defines sin, cos, sqrt, floor,
  # memcpy, ... (ported from musl): once the linker takes it for one helper
  # (__aeabi_ldivmod, an unwinder's personality), its math replaces the C
  # library's, and the results differ from glibc's in the last bits. GCC's
  # libgcc.a provides the helpers instead (no unwind tables: no personality
  # routine), so every math function comes from the board's libm.
  # tests/test_glibc_versions.py checks that no artifact holds compiler_rt.
  set(MYRIO_LIBGCC "" CACHE FILEPATH "GCC's libgcc.a for ARM EABI (empty: arm-linux-gnueabi-gcc's)")
  if(NOT MYRIO_LIBGCC)
    find_program(_myrio_gcc arm-linux-gnueabi-gcc)
    if(_myrio_gcc)
      execute_process(COMMAND ${_myrio_gcc} -print-libgcc-file-name OUTPUT_VARIABLE MYRIO_LIBGCC
                      OUTPUT_STRIP_TRAILING_WHITESPACE)
    endif()
  endif()
  if(NOT EXISTS "${MYRIO_LIBGCC}")
    message(FATAL_ERROR "libgcc.a for ARM not found ('${MYRIO_LIBGCC}'): apt-get install "
                        "gcc-arm-linux-gnueabi, or -DMYRIO_LIBGCC=<libgcc.a>")
  endif()
  set(CMAKE_C_STANDARD_LIBRARIES_INIT "\"${MYRIO_LIBGCC}\"")
  # Zig cannot link glibc statically: the tools and tests link dynamically
  set(STEWART_STATIC_TOOLS OFF)
else()
  message(FATAL_ERROR "MYRIO_COMPILER=${MYRIO_COMPILER}: zig or gcc")
endif()
set(CMAKE_C_FLAGS_INIT "${_myrio_flags}")

set(CMAKE_FIND_ROOT_PATH ${MYRIO_SYSROOT})
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)

find_program(MYRIO_QEMU qemu-arm)
if(MYRIO_QEMU)
  set(CMAKE_CROSSCOMPILING_EMULATOR ${MYRIO_QEMU} -L ${MYRIO_SYSROOT})
endif()
