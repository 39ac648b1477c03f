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

# The manual page, from the binary's own help (`sparsenvs help --man`), made when installing, and
# the package's copyright file (docs/copyright, in Debian's machine-readable format).
install(CODE "
  execute_process(COMMAND $<TARGET_FILE:sparsenvs> help --man OUTPUT_FILE ${CMAKE_CURRENT_BINARY_DIR}/sparsenvs.1 RESULT_VARIABLE man_status)
  if(NOT man_status EQUAL 0)
    message(FATAL_ERROR \"sparsenvs help --man failed: \${man_status}\")
  endif()
  execute_process(COMMAND gzip -9 -n -f ${CMAKE_CURRENT_BINARY_DIR}/sparsenvs.1 RESULT_VARIABLE gzip_status)
  if(NOT gzip_status EQUAL 0)
    message(FATAL_ERROR \"gzip of sparsenvs.1 failed\")
  endif()")
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/sparsenvs.1.gz DESTINATION ${CMAKE_INSTALL_MANDIR}/man1)
install(FILES ${CMAKE_SOURCE_DIR}/docs/copyright DESTINATION ${CMAKE_INSTALL_DOCDIR})
