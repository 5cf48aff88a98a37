# The "myrio" I/O backend of stewart_board (board_io_myrio.c) and its test.
# Included by runtime_c/CMakeLists.txt.
#
# With NI's C Support for myRIO (not part of this project; its sources are
# given, never copied):
#   -DMYRIO_C_SUPPORT_DIR=/path/to/the/folder/with/MyRio.c
# defines
#   myrio_c_support   NI's MyRio.c, NiFpga.c, AIO.c, DIO.c, PWM.c (and their
#                     headers, MyRio1900.h and the personality's
#                     NiFpga_MyRio1900Fpga*.h), unmodified, compiled with
#                     -DMyRio_1900, NI's warnings left alone, and a generated
#                     myRIO.h (MyRio.c's spelling of MyRio.h) on their include
#                     path only; links dl and pthread. NI's 2015 and later
#                     layout only (MyRio_Dio {dir, out, in, bit}); a 2013
#                     (Fpga10) tree is refused with one error naming it
#   board_io_myrio    the backend on them; STEWART_BOARD_HAVE_MYRIO is ON
# and the board program links board_io_myrio (defining STEWART_BOARD_WITH_MYRIO
# for its --io myrio). NI's NiFpga.c loads libNiFpga.so from the board at run
# time (dlopen): a program with this backend links dynamically.
#
# Without it, the backend is compiled only against the fake of NI's API
# (tests/fakes/myrio/, by tests/CMakeLists.txt: board_io_myrio_fake, for
# test_board_io_myrio only): the fake is never linked into a program that runs
# on a board.
set(MYRIO_C_SUPPORT_DIR "" CACHE PATH
    "Folder of NI's C Support for myRIO sources (MyRio.c, NiFpga.c, ...); empty: no myrio backend")
set(STEWART_MYRIO_IO_DIR "${CMAKE_CURRENT_LIST_DIR}")
get_filename_component(STEWART_BOARD_SOURCE_DIR "${CMAKE_CURRENT_LIST_DIR}/../.." ABSOLUTE)
if(NOT EXISTS "${STEWART_GENERATED_DIR}/stewart_board_config.h")
  message(FATAL_ERROR "${STEWART_GENERATED_DIR}/stewart_board_config.h is missing: "
                      "run `python -m modelgen generate`")
endif()

set(STEWART_BOARD_HAVE_MYRIO OFF)
if(MYRIO_C_SUPPORT_DIR)
  set(_ni_sources "")
  set(_ni_dirs "")
  foreach(f MyRio.c NiFpga.c AIO.c DIO.c PWM.c MyRio.h NiFpga.h MyRio1900.h AIO.h DIO.h PWM.h)
    file(GLOB_RECURSE _found "${MYRIO_C_SUPPORT_DIR}/${f}")
    list(FILTER _found EXCLUDE REGEX "/[Ee]xamples?/")
    if(NOT _found)
      message(FATAL_ERROR "MYRIO_C_SUPPORT_DIR=${MYRIO_C_SUPPORT_DIR}: ${f} not found "
                          "(NI's C Support for myRIO: MyRio.c, NiFpga.c, AIO.c, DIO.c, PWM.c and headers)")
    endif()
    list(GET _found 0 _first)
    get_filename_component(_dir "${_first}" DIRECTORY)
    list(APPEND _ni_dirs "${_dir}")
    if(f MATCHES "\\.c$")
      list(APPEND _ni_sources "${_first}")
    endif()
  endforeach()
  file(GLOB_RECURSE _personality "${MYRIO_C_SUPPORT_DIR}/NiFpga_MyRio1900Fpga*.h")
  if(NOT _personality)
    message(FATAL_ERROR "MYRIO_C_SUPPORT_DIR=${MYRIO_C_SUPPORT_DIR}: the personality's header "
                        "NiFpga_MyRio1900Fpga*.h not found")
  endif()
  foreach(_p ${_personality})
    get_filename_component(_dir "${_p}" DIRECTORY)
    list(APPEND _ni_dirs "${_dir}")
  endforeach()
  list(REMOVE_DUPLICATES _ni_dirs)
  # The layout this backend is written for (2015 and later): MyRio_Dio
  # {dir, out, in, bit} and MyRio_Aio {val, wght, ofst, ..., scale_weight,
  # scale_offset}. The 2013 trees (the Fpga10 personality) have another DIO
  # struct and AI scale constants in FPGA registers: refused, by name.
  file(GLOB_RECURSE _dio_h "${MYRIO_C_SUPPORT_DIR}/DIO.h")
  file(GLOB_RECURSE _aio_h "${MYRIO_C_SUPPORT_DIR}/AIO.h")
  list(FILTER _dio_h EXCLUDE REGEX "/[Ee]xamples?/")
  list(FILTER _aio_h EXCLUDE REGEX "/[Ee]xamples?/")
  list(GET _dio_h 0 _dio_h)
  list(GET _aio_h 0 _aio_h)
  file(READ "${_dio_h}" _text)
  string(REGEX MATCH "typedef[ \t\r\n]+struct[^{]*{([^}]*)}[ \t\r\n]*MyRio_Dio" _m "${_text}")
  set(_dio "${CMAKE_MATCH_1}")
  file(READ "${_aio_h}" _text)
  string(REGEX MATCH "typedef[ \t\r\n]+struct[^{]*{([^}]*)}[ \t\r\n]*MyRio_Aio" _m "${_text}")
  set(_aio "${CMAKE_MATCH_1}")
  set(_missing "")
  foreach(_f dir out in bit)
    if(NOT _dio MATCHES "[^A-Za-z0-9_]${_f}[ \t]*;")
      list(APPEND _missing "MyRio_Dio.${_f}")
    endif()
  endforeach()
  foreach(_f val wght ofst is_signed scale_weight scale_offset)
    if(NOT _aio MATCHES "[^A-Za-z0-9_]${_f}[ \t]*;")
      list(APPEND _missing "MyRio_Aio.${_f}")
    endif()
  endforeach()
  set(_fpga "")
  foreach(_p ${_personality})
    get_filename_component(_n "${_p}" NAME_WE)
    list(APPEND _fpga "${_n}")
  endforeach()
  if(_missing)
    string(REGEX REPLACE "[ \t\r\n]+" " " _dio_found "${_dio}")
    list(JOIN _missing ", " _missing)
    message(FATAL_ERROR "MYRIO_C_SUPPORT_DIR=${MYRIO_C_SUPPORT_DIR}: an unsupported C Support "
                        "layout (personality ${_fpga}; MyRio_Dio {${_dio_found}} in ${_dio_h}; "
                        "no ${_missing}): this backend needs NI's 2015 or later C Support for "
                        "myRIO (MyRio_Dio {dir, out, in, bit}, AI scaling in MyRio_Aio); the "
                        "2013 (Fpga10) layout is not supported")
  endif()
  # NI's MyRio.c includes "myRIO.h", the file is MyRio.h (NI's Windows tools
  # ignore case): a generated myRIO.h that includes MyRio.h, on the include
  # path of NI's sources only
  set(_shim "${CMAKE_CURRENT_BINARY_DIR}/myrio_case_shim")
  file(WRITE "${_shim}/myRIO.h.new"
       "/* generated by runtime_c/apps/board/io/myrio/myrio.cmake: NI's MyRio.c includes \"myRIO.h\", the file is MyRio.h */\n"
       "#include \"MyRio.h\"\n")
  file(COPY_FILE "${_shim}/myRIO.h.new" "${_shim}/myRIO.h" ONLY_IF_DIFFERENT)
  message(STATUS "myrio backend: NI's C Support for myRIO from ${MYRIO_C_SUPPORT_DIR} (${_fpga})")

  add_library(myrio_c_support STATIC ${_ni_sources})
  # NI's code as NI ships it: its own C dialect, none of this project's warnings
  set_target_properties(myrio_c_support PROPERTIES C_STANDARD 99 C_EXTENSIONS ON)
  target_compile_options(myrio_c_support PRIVATE -w -Wno-error)
  target_compile_definitions(myrio_c_support PUBLIC MyRio_1900)
  target_include_directories(myrio_c_support SYSTEM PUBLIC ${_ni_dirs})
  target_include_directories(myrio_c_support SYSTEM PRIVATE "${_shim}")
  target_link_libraries(myrio_c_support PUBLIC dl pthread)

  add_library(board_io_myrio STATIC "${STEWART_MYRIO_IO_DIR}/board_io_myrio.c")
  target_include_directories(board_io_myrio PUBLIC "${STEWART_MYRIO_IO_DIR}" "${STEWART_BOARD_SOURCE_DIR}"
                             PRIVATE "${STEWART_GENERATED_DIR}")
  target_link_libraries(board_io_myrio PUBLIC myrio_c_support m)
  set(STEWART_BOARD_HAVE_MYRIO ON)
endif()
