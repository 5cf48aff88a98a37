# The C unit tests (ctest), laid out as the sources they test: controller/,
# sim/, board/ and board/link/; fakes/myrio/ the fake of NI's C Support API
# the myrio backend's test runs on (never linked into a program for a board).
# check.h is every test's CHECK macro. The board's tests need the board
# program's modules (STEWART_BUILD_BOARD).

# the controller: linear algebra against closed forms, every status code
foreach(t test_linalg test_controller)
  add_executable(${t} controller/${t}.c)
  target_include_directories(${t} PRIVATE "${PROJECT_SOURCE_DIR}/src/controller"
                             "${CMAKE_CURRENT_SOURCE_DIR}" "${STEWART_GENERATED_DIR}")
  target_link_libraries(${t} PRIVATE stewart_model_static)
  add_test(NAME ${t} COMMAND ${t})
endforeach()
add_test(NAME hover_example COMMAND stewart_hover_example)

# the closed loop in C
add_executable(test_sim sim/test_sim.c "${PROJECT_SOURCE_DIR}/src/sim/stewart_sim.c")
target_include_directories(test_sim PRIVATE "${PROJECT_SOURCE_DIR}/src/sim"
                           "${CMAKE_CURRENT_SOURCE_DIR}" "${STEWART_GENERATED_DIR}")
target_link_libraries(test_sim PRIVATE stewart_model_static m)
if(STEWART_STATIC_TOOLS)
  target_link_options(test_sim PRIVATE -static)
endif()
add_test(NAME test_sim COMMAND test_sim)

# the myrio backend against the fake of NI's API (apps/board/io/myrio/myrio.cmake)
add_library(board_io_myrio_fake STATIC "${STEWART_MYRIO_IO_DIR}/board_io_myrio.c"
                                       fakes/myrio/fake_myrio.c)
target_include_directories(board_io_myrio_fake
  PUBLIC "${STEWART_MYRIO_IO_DIR}" "${STEWART_BOARD_SOURCE_DIR}"
         "${CMAKE_CURRENT_SOURCE_DIR}/fakes/myrio" "${STEWART_GENERATED_DIR}")
target_link_libraries(board_io_myrio_fake PUBLIC m)
add_executable(test_board_io_myrio board/test_board_io_myrio.c)
target_include_directories(test_board_io_myrio PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(test_board_io_myrio PRIVATE board_io_myrio_fake)
add_test(NAME test_board_io_myrio COMMAND test_board_io_myrio)

if(STEWART_BUILD_BOARD)
  # the supervisor: every transition of the table, the fault sources
  add_executable(test_supervisor board/test_supervisor.c)
  target_include_directories(test_supervisor PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
  target_link_libraries(test_supervisor PRIVATE stewart_board_core)
  # the link codec against the golden vectors the Python codec wrote
  add_executable(test_link board/link/test_link.c)
  target_link_libraries(test_link PRIVATE stewart_board_core)
  # the MAC against RFC 4231's and FIPS 180-4's vectors
  add_executable(test_link_mac board/link/test_link_mac.c)
  target_include_directories(test_link_mac PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
  target_link_libraries(test_link_mac PRIVATE stewart_board_core)
  if(STEWART_STATIC_TOOLS)
    foreach(t test_supervisor test_link test_link_mac)
      target_link_options(${t} PRIVATE -static)
    endforeach()
  endif()
  add_test(NAME test_supervisor COMMAND test_supervisor)
  add_test(NAME test_link COMMAND test_link "${CMAKE_CURRENT_SOURCE_DIR}/board/link/link_vectors.json")
  add_test(NAME test_link_mac COMMAND test_link_mac
           "${CMAKE_CURRENT_SOURCE_DIR}/board/link/rfc4231_hmac_sha256.txt")
endif()
