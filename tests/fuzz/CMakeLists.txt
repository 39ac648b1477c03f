# One libFuzzer binary per harness (-DSPARSENVS_FUZZ=ON; scripts/fuzz.sh builds and runs them).
file(GLOB harnesses ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cc)
foreach(harness ${harnesses})
  get_filename_component(name ${harness} NAME_WE)
  add_executable(${name} ${harness} fuzz_target.cc)
  target_compile_definitions(${name} PRIVATE SPARSENVS_FUZZING)
  target_link_libraries(${name} PRIVATE sparsenvs_io sparsenvs_datagen)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
# The furniture harness repacks archives with libzip itself.
target_link_libraries(furniture_archive_fuzz PRIVATE PkgConfig::LIBZIP)
# The splat PLY reader and the splats' arrays need no LibTorch: built from their sources here.
target_sources(splat_ply_fuzz PRIVATE ${CMAKE_SOURCE_DIR}/pipeline/stages/splat_ply.cc ${CMAKE_SOURCE_DIR}/model/splats.cc)
# The checkpoint's layout and the network's config are read without LibTorch: built from their sources too.
target_sources(checkpoint_fuzz PRIVATE ${CMAKE_SOURCE_DIR}/pipeline/render/checkpoint_file.cc ${CMAKE_SOURCE_DIR}/model/network_config.cc)
