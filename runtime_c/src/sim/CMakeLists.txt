# libstewart_sim: the closed loop (the generated plant, the sensors, the faults
# and the controller) in one C call, for runtime_py's `sim --loop c` and Monte
# Carlo studies (loaded through ctypes). It links the static libraries (the
# controller's and stewart_model_static, the other generated functions), so the
# generated plant functions it needs stay inside it, hidden.
add_library(stewart_sim SHARED stewart_sim.c)
set_target_properties(stewart_sim PROPERTIES C_VISIBILITY_PRESET hidden)
target_include_directories(stewart_sim PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}"
                           PRIVATE "${STEWART_GENERATED_DIR}")
target_link_libraries(stewart_sim PRIVATE stewart_model_static m)
# its own controller and plant even where another copy of the controller is loaded
# (the export map: the STEWART_API functions, not the generated code's)
target_link_options(stewart_sim PRIVATE -Wl,--gc-sections -Wl,-Bsymbolic
                    "-Wl,--version-script=${STEWART_EXPORT_MAP}")
set_target_properties(stewart_sim PROPERTIES LINK_DEPENDS "${STEWART_EXPORT_MAP}")

# the benchmark (runtime_py bench-loop): a scenario through stewart_sim_run,
# the reference from the board program's scenario.c
add_executable(stewart_sim_bench "${PROJECT_SOURCE_DIR}/bench/bench_sim.c" stewart_sim.c
               "${PROJECT_SOURCE_DIR}/apps/board/scenario.c")
target_include_directories(stewart_sim_bench PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}"
                           "${PROJECT_SOURCE_DIR}/apps/board" "${STEWART_GENERATED_DIR}")
target_link_libraries(stewart_sim_bench PRIVATE stewart_model_static m)
if(STEWART_STATIC_TOOLS)
  target_link_options(stewart_sim_bench PRIVATE -static)
endif()
