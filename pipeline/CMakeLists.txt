# sparsenvs_pipeline: the stages. Depends on io and model; the io<->tensor bridge lives here.
add_library(sparsenvs_pipeline
  bench.cc
  checkpoint.cc
  distributed.cc
  colmap_runner.cc
  evaluate.cc
  export.cc
  few_view_sfm.cc
  furniture.cc
  import.cc
  mesh.cc
  novel_views.cc
  photos.cc
  sfm.cc
  stage.cc
  synth.cc
  metrics.cc
  plot.cc
  pose_error.cc
  protocol.cc
  render_image.cc
  tensor_bridge.cc
  train.cc
  training_data.cc
)
target_compile_options(sparsenvs_pipeline PRIVATE ${SPARSENVS_WARNINGS})
# ProcessGroupGloo.hpp is only declared with these (Debian's LibTorch is built with c10d and Gloo).
# The default weights are looked for in the source tree too (LocateWeights), so any directory works.
set_source_files_properties(protocol.cc PROPERTIES COMPILE_DEFINITIONS "SPARSENVS_SOURCE_DIR=\"${CMAKE_SOURCE_DIR}\"")
set_source_files_properties(distributed.cc PROPERTIES COMPILE_DEFINITIONS "USE_DISTRIBUTED;USE_C10D_GLOO")
target_link_libraries(sparsenvs_pipeline PUBLIC sparsenvs_io sparsenvs_model PRIVATE opencv_calib3d opencv_imgcodecs Ceres::ceres SQLite::SQLite3 assimp::assimp PkgConfig::LIBZIP)

add_subdirectory(cli)
