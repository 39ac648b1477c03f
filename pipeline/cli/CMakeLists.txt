# The `sparsenvs` binary: a table of subcommands over the stages.
add_executable(sparsenvs main.cc commands.cc option_groups.cc)
target_compile_options(sparsenvs PRIVATE ${SPARSENVS_WARNINGS})
target_link_libraries(sparsenvs PRIVATE sparsenvs_nvs sparsenvs_datagen Boost::program_options)
