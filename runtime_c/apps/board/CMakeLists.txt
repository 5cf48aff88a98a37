# stewart_board: the program that runs on the myRIO (and, with the sim backend,
# on the host and under qemu-arm), built with the library by the same CMake.
# Its modules are a static library, so that the unit test of the supervisor
# links them too.
find_package(Threads REQUIRED)

# libsodium's SHA-256, HMAC-SHA256 and constant-time compare, unchanged
# (third_party/libsodium/VENDOR.md): its own code, so not the project's -Werror
set(SODIUM_DIR "${PROJECT_SOURCE_DIR}/third_party/libsodium")
add_library(stewart_sodium STATIC "${SODIUM_DIR}/src/hash_sha256_cp.c"
            "${SODIUM_DIR}/src/auth_hmacsha256.c" "${SODIUM_DIR}/src/verify.c")
target_include_directories(stewart_sodium PUBLIC "${SODIUM_DIR}/include")
target_compile_options(stewart_sodium PRIVATE -w)
set_target_properties(stewart_sodium PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_library(stewart_board_core STATIC
  rt_loop.c supervisor.c homing.c board_log.c scenario.c metrics.c inject.c
  board_app.c board_report.c io/sim/board_io_sim.c link/link.c link/link_board.c link/link_mac.c)
target_include_directories(stewart_board_core PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}"
                           "${CMAKE_CURRENT_SOURCE_DIR}/link" "${CMAKE_CURRENT_SOURCE_DIR}/io/sim"
                           "${STEWART_GENERATED_DIR}")
target_link_libraries(stewart_board_core PUBLIC stewart_model_static stewart_sodium Threads::Threads m)

add_executable(stewart_board main.c day_one.c)   # day_one: the first day on a board
target_link_libraries(stewart_board PRIVATE stewart_board_core)
if(STEWART_BOARD_HAVE_MYRIO)     # io/myrio/myrio.cmake: NI's C Support for myRIO was given
  target_link_libraries(stewart_board PRIVATE board_io_myrio)
  target_compile_definitions(stewart_board PRIVATE STEWART_BOARD_WITH_MYRIO)
elseif(STEWART_STATIC_TOOLS)
  # static like the tools: it runs on any NI Linux RT image and under qemu-arm
  # (NI's NiFpga.c loads libNiFpga.so at run time: with the myrio backend it is dynamic)
  target_link_options(stewart_board PRIVATE -static)
endif()
install(TARGETS stewart_board RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")

# the link's cost per datagram (bench-c: encode + tag, decode + authenticate)
add_executable(stewart_bench_link "${PROJECT_SOURCE_DIR}/bench/bench_link_mac.c")
target_link_libraries(stewart_bench_link PRIVATE stewart_board_core)
if(STEWART_STATIC_TOOLS)
  target_link_options(stewart_bench_link PRIVATE -static)
endif()
