# The `sparsenvs` binary: a table of subcommands over the stages.
add_executable(sparsenvs main.cc commands.cc option_groups.cc)
target_compile_options(sparsenvs PRIVATE ${SPARSENVS_WARNINGS})
target_link_libraries(sparsenvs PRIVATE sparsenvs_nvs sparsenvs_datagen Boost::program_options)

# `cmake --install`: the binary, the default weights where LocateWeights looks for them
# (pipeline/eval/protocol.h: kInstalledWeightsDir) and the shipped example.
include(GNUInstallDirs)
install(TARGETS sparsenvs RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# The default weights are the file protocol.h names, read from there so that the two cannot drift.
file(STRINGS ${CMAKE_SOURCE_DIR}/pipeline/eval/protocol.h default_weights REGEX "kDefaultCheckpoint\\[\\] = ")
string(REGEX REPLACE ".*= \"([^\"]+)\".*" "\\1" default_weights "${default_weights}")
if(NOT EXISTS ${CMAKE_SOURCE_DIR}/${default_weights})
  message(FATAL_ERROR "the default weights ${default_weights} (pipeline/eval/protocol.h) are missing")
endif()
install(FILES ${CMAKE_SOURCE_DIR}/${default_weights} DESTINATION share/sparsenvs/weights)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/examples/fern3 DESTINATION share/sparsenvs/examples)
