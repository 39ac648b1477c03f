# The `sparsenvs` binary: a table of subcommands over the stages.
add_executable(sparsenvs main.cc commands.cc option_groups.cc eval_commands.cc sfm_commands.cc stage_commands.cc train_commands.cc)
target_compile_options(sparsenvs PRIVATE ${SPARSENVS_WARNINGS})
target_link_libraries(sparsenvs PRIVATE sparsenvs_stages sparsenvs_eval sparsenvs_datagen Boost::program_options)

# `cmake --install`: the binary, the default weights where LocateWeights looks for them (the top
# level's SPARSENVS_DEFAULT_WEIGHTS into SPARSENVS_INSTALLED_WEIGHTS_DIR) and the shipped example.
include(GNUInstallDirs)
install(TARGETS sparsenvs RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
if(NOT EXISTS ${CMAKE_SOURCE_DIR}/${SPARSENVS_DEFAULT_WEIGHTS})
  message(FATAL_ERROR "the default weights ${SPARSENVS_DEFAULT_WEIGHTS} (SPARSENVS_DEFAULT_WEIGHTS in CMakeLists.txt) are missing")
endif()
install(FILES ${CMAKE_SOURCE_DIR}/${SPARSENVS_DEFAULT_WEIGHTS} DESTINATION ${SPARSENVS_INSTALLED_WEIGHTS_DIR})
install(DIRECTORY ${CMAKE_SOURCE_DIR}/examples/fern3 DESTINATION share/sparsenvs/examples)
