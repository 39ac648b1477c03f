# The `sparsenvs` binary: a table of subcommands over the pipeline's stages.
add_executable(sparsenvs main.cc commands.cc)
target_compile_options(sparsenvs PRIVATE ${SPARSENVS_WARNINGS})
target_link_libraries(sparsenvs PRIVATE sparsenvs_pipeline Boost::program_options)
