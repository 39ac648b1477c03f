# The tests mirror the source tree: one test file per unit (tests/pipeline/sfm/sfm_test.cc tests
# pipeline/sfm/sfm.cc), and one test binary per folder, so that a folder's files are compiled
# together (the unity build reads LibTorch's headers once per batch, not once per file). Each test
# file is its own CTest test, named after the file, running that file's test suites only.
#
# Labels: unit (no data), data (needs ../shared/data), colmap (runs the colmap binary), stability
# (hard numerical cases, fp32 against fp64), distributed (several training processes on loopback),
# and fast: the tests whose whole set runs in under 2 minutes on 2 cores (`ctest -L fast`).
set(SPARSENVS_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH "Root of the shared evaluation/training data")

add_library(sparsenvs_test_support STATIC test_support.cc)
target_link_libraries(sparsenvs_test_support PUBLIC sparsenvs_io GTest::gtest)
target_include_directories(sparsenvs_test_support PUBLIC ${CMAKE_SOURCE_DIR})
# The binary the tests run: this build's, unless SPARSENVS_TEST_BINARY names another (the sanitizer
# pass of scripts/test.sh runs its test binaries against the first pass's sparsenvs).
set(SPARSENVS_TEST_BINARY "" CACHE FILEPATH "sparsenvs binary for the tests to run (default: this build's)")
if(SPARSENVS_TEST_BINARY)
  set(binary_under_test "${SPARSENVS_TEST_BINARY}")
else()
  set(binary_under_test "$<TARGET_FILE:sparsenvs>")
endif()
target_compile_definitions(sparsenvs_test_support PUBLIC
  SPARSENVS_DATA_DIR="${SPARSENVS_DATA_DIR}"
  SPARSENVS_BINARY="${binary_under_test}"
  SPARSENVS_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  SPARSENVS_BUILD_DIR="${CMAKE_BINARY_DIR}")

# sparsenvs_tests(BINARY [RUNS_BINARY] LIBS lib... TESTS file labels [file labels]...)
# Builds BINARY from the files and adds one CTest test per file, `<file stem>`, with its labels
# (","-separated) and a --gtest_filter of the suites the file defines. RUNS_BINARY: some of the
# files run the `sparsenvs` binary, which is then built first.
function(sparsenvs_tests binary)
  cmake_parse_arguments(T "RUNS_BINARY" "" "LIBS;TESTS" ${ARGN})
  set(files "")
  list(LENGTH T_TESTS count)
  math(EXPR last "${count} - 1")
  foreach(i RANGE 0 ${last} 2)
    math(EXPR j "${i} + 1")
    list(GET T_TESTS ${i} file)
    list(GET T_TESTS ${j} labels)
    list(APPEND files ${file})
    # TEST(Suite, ...) and TEST_F(Suite, ...) run as Suite.*; TEST_P suites instantiated as
    # INSTANTIATE_TEST_SUITE_P(Prefix, Suite, ...) run as Prefix/Suite.*.
    file(STRINGS ${CMAKE_CURRENT_SOURCE_DIR}/${file} lines REGEX "^(TEST(_F)?\\(|INSTANTIATE_TEST_SUITE_P\\()")
    set(suites "")
    foreach(line IN LISTS lines)
      if(line MATCHES "^INSTANTIATE_TEST_SUITE_P\\(([A-Za-z0-9_]+), *([A-Za-z0-9_]+)")
        list(APPEND suites "${CMAKE_MATCH_1}/${CMAKE_MATCH_2}.*")
      elseif(line MATCHES "^TEST(_F)?\\(([A-Za-z0-9_]+),")
        list(APPEND suites "${CMAKE_MATCH_2}.*")
      endif()
    endforeach()
    list(REMOVE_DUPLICATES suites)
    if(NOT suites)
      message(FATAL_ERROR "${file}: no TEST, TEST_F or INSTANTIATE_TEST_SUITE_P found: its CTest test would run nothing")
    endif()
    string(REPLACE ";" ":" filter "${suites}")
    get_filename_component(name ${file} NAME_WE)
    add_test(NAME ${name} COMMAND ${binary} --gtest_filter=${filter})
    string(REPLACE "," ";" labels "${labels}")
    set_tests_properties(${name} PROPERTIES LABELS "${labels}")
  endforeach()
  add_executable(${binary} ${files})
  target_compile_options(${binary} PRIVATE ${SPARSENVS_WARNINGS})
  target_link_libraries(${binary} PRIVATE sparsenvs_test_support ${T_LIBS} GTest::gtest_main)
  if(T_RUNS_BINARY AND NOT SPARSENVS_TEST_BINARY)
    add_dependencies(${binary} sparsenvs)
  endif()
endfunction()

sparsenvs_tests(io_tests TESTS
  io/camera_test.cc unit,fast
  io/npy_test.cc unit,fast
  io/colmap_model_test.cc unit,fast
  io/image_io_test.cc unit,fast
  io/gif_test.cc unit,fast
  io/depth_io_test.cc unit,fast
  io/scene_formats_test.cc unit,fast
  io/workspace_test.cc unit,fast
  io/llff_data_test.cc data
  io/blender_data_test.cc data
  io/exif_data_test.cc data)

sparsenvs_tests(model_tests LIBS sparsenvs_model sparsenvs_sfm TESTS
  model/volume_rendering_test.cc unit,fast
  model/network_test.cc unit
  model/attention_test.cc unit,fast
  model/small_attention_test.cc unit,fast
  model/bilinear_test.cc unit,fast
  model/sampling_test.cc unit,fast
  model/stability_test.cc stability
  model/precision_test.cc unit,fast
  model/fused_kernels_test.cc unit,fast
  model/splats_test.cc unit,fast
  # Links Ceres (through the sfm library) as the binary does, to check which BLAS LibTorch binds.
  model/blas_test.cc unit,fast)

sparsenvs_tests(common_tests LIBS sparsenvs_common TESTS
  pipeline/common/photos_test.cc unit,fast
  pipeline/common/metrics_test.cc unit,fast
  pipeline/common/plot_test.cc unit,fast
  pipeline/common/stage_test.cc unit,fast)

sparsenvs_tests(sfm_tests RUNS_BINARY LIBS sparsenvs_sfm TESTS
  pipeline/sfm/sfm_test.cc colmap
  pipeline/sfm/normalize_test.cc unit,fast
  pipeline/sfm/pose_error_test.cc unit,fast
  pipeline/sfm/few_view_sfm_test.cc unit,fast
  pipeline/sfm/import_test.cc unit,fast
  pipeline/sfm/video_frames_test.cc unit,fast
  pipeline/sfm/prepare_test.cc colmap
  pipeline/sfm/import_export_data_test.cc data
  pipeline/sfm/colmap_crosscheck_test.cc colmap,data)

sparsenvs_tests(datagen_tests RUNS_BINARY LIBS sparsenvs_datagen sparsenvs_render PkgConfig::LIBZIP TESTS
  pipeline/datagen/synth_test.cc unit,fast
  pipeline/datagen/mesh_test.cc unit,fast
  pipeline/datagen/furniture_test.cc unit,fast)

sparsenvs_tests(render_tests LIBS sparsenvs_render TESTS
  pipeline/render/checkpoint_test.cc unit,fast
  pipeline/render/tensor_bridge_test.cc unit,fast
  pipeline/render/training_data_test.cc unit,fast
  pipeline/render/render_image_test.cc unit,fast)

sparsenvs_tests(train_tests RUNS_BINARY LIBS sparsenvs_train sparsenvs_eval sparsenvs_datagen TESTS
  pipeline/train/train_test.cc unit,fast
  pipeline/train/few_view_losses_test.cc unit,fast
  pipeline/train/grow_test.cc unit,fast
  pipeline/train/average_test.cc unit,fast
  pipeline/train/default_weights_test.cc unit,fast
  pipeline/train/distributed_test.cc distributed)

sparsenvs_tests(eval_tests LIBS sparsenvs_eval TESTS
  pipeline/eval/depth_points_test.cc unit,fast
  pipeline/eval/evaluate_test.cc unit,fast
  pipeline/eval/model_info_test.cc unit,fast
  pipeline/eval/protocol_data_test.cc data)

sparsenvs_tests(stages_tests LIBS sparsenvs_stages TESTS
  pipeline/stages/camera_path_test.cc unit,fast
  pipeline/stages/splat_fit_test.cc unit,fast
  pipeline/stages/splat_finetune_test.cc unit
  pipeline/stages/splat_viewer_test.cc browser
  pipeline/stages/infer_test.cc unit,fast
  pipeline/stages/render_stage_test.cc unit,fast
  pipeline/stages/render_cameras_test.cc unit,fast
  pipeline/stages/eval_stage_test.cc unit,fast
  pipeline/stages/finetune_test.cc unit,fast
  pipeline/stages/finetune_data_test.cc unit,fast
  pipeline/stages/run_test.cc unit,fast)

sparsenvs_tests(cli_tests RUNS_BINARY LIBS sparsenvs_render sparsenvs_sfm TESTS
  pipeline/cli/cli_test.cc unit
  pipeline/cli/bad_input_corpus_test.cc unit
  pipeline/cli/run_records_test.cc unit
  pipeline/cli/kill_rerun_test.cc unit,colmap
  pipeline/cli/install_test.cc colmap)

# What each long test takes (seconds on 2 cores), so that a fresh build's `ctest -j` starts them
# first and fills the other core with the short ones; ctest learns the costs itself after a run.
set_tests_properties(bad_input_corpus_test PROPERTIES COST 260)
set_tests_properties(sfm_test PROPERTIES COST 120)
set_tests_properties(kill_rerun_test PROPERTIES COST 90)
set_tests_properties(install_test PROPERTIES COST 70)
set_tests_properties(prepare_test PROPERTIES COST 50)
set_tests_properties(cli_test network_test PROPERTIES COST 40)

# The fuzz harnesses (tests/fuzz) replayed over their committed corpus.
sparsenvs_tests(fuzz_tests LIBS sparsenvs_datagen sparsenvs_stages PkgConfig::LIBZIP TESTS
  fuzz/corpus_replay_test.cc unit,fast)
file(GLOB fuzz_harnesses ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/*_fuzz.cc)
target_sources(fuzz_tests PRIVATE fuzz/fuzz_target.cc ${fuzz_harnesses})
