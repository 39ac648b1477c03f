# One test binary per unit, mirroring the source tree. Labels: unit (no data), data (needs
# ../shared/data), colmap (needs the colmap binary).
set(SPARSENVS_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH "Root of the shared evaluation/training data")

add_library(sparsenvs_test_support STATIC test_support.cc)
target_link_libraries(sparsenvs_test_support PUBLIC sparsenvs_io GTest::gtest)
target_include_directories(sparsenvs_test_support PUBLIC ${CMAKE_SOURCE_DIR})
target_compile_definitions(sparsenvs_test_support PUBLIC
  SPARSENVS_DATA_DIR="${SPARSENVS_DATA_DIR}"
  SPARSENVS_BINARY="$<TARGET_FILE:sparsenvs>"
  SPARSENVS_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

function(sparsenvs_test name source labels)
  add_executable(${name} ${source})
  target_compile_options(${name} PRIVATE ${SPARSENVS_WARNINGS})
  target_link_libraries(${name} PRIVATE sparsenvs_test_support ${ARGN} GTest::gtest_main)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES LABELS "${labels}")
endfunction()

sparsenvs_test(camera_test io/camera_test.cc "unit")
sparsenvs_test(npy_test io/npy_test.cc "unit")
sparsenvs_test(colmap_model_test io/colmap_model_test.cc "unit")
sparsenvs_test(image_io_test io/image_io_test.cc "unit")
sparsenvs_test(scene_formats_test io/scene_formats_test.cc "unit")
sparsenvs_test(workspace_test io/workspace_test.cc "unit")
sparsenvs_test(llff_data_test io/llff_data_test.cc "data")
sparsenvs_test(blender_data_test io/blender_data_test.cc "data")
sparsenvs_test(exif_data_test io/exif_data_test.cc "data")
sparsenvs_test(volume_rendering_test model/volume_rendering_test.cc "unit" sparsenvs_model)
sparsenvs_test(photos_test pipeline/photos_test.cc "unit" sparsenvs_pipeline)
sparsenvs_test(network_test model/network_test.cc "unit" sparsenvs_model)
sparsenvs_test(train_test pipeline/train_test.cc "unit" sparsenvs_pipeline)
sparsenvs_test(synth_test pipeline/synth_test.cc "unit" sparsenvs_pipeline)
sparsenvs_test(metrics_test pipeline/metrics_test.cc "unit" sparsenvs_pipeline)
sparsenvs_test(evaluate_test pipeline/evaluate_test.cc "unit" sparsenvs_pipeline)
sparsenvs_test(cli_test pipeline/cli_test.cc "unit" sparsenvs_pipeline)
sparsenvs_test(import_export_data_test pipeline/import_export_data_test.cc "data" sparsenvs_pipeline)
sparsenvs_test(sfm_test pipeline/sfm_test.cc "colmap" sparsenvs_pipeline)
add_dependencies(sfm_test sparsenvs)
sparsenvs_test(colmap_crosscheck_test pipeline/colmap_crosscheck_test.cc "colmap;data" sparsenvs_pipeline)
add_dependencies(cli_test sparsenvs)
add_dependencies(import_export_data_test sparsenvs)
add_dependencies(colmap_crosscheck_test sparsenvs)
