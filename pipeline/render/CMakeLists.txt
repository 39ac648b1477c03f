# The network applied to scenes: scenes as tensors, checkpoint files, images rendered in tiles, one
# view rendered and scored, where the weights are.
sparsenvs_library(sparsenvs_render checkpoint.cc checkpoint_file.cc render_image.cc tensor_bridge.cc training_data.cc view_renderer.cc weights.cc)
target_link_libraries(sparsenvs_render PUBLIC sparsenvs_io sparsenvs_model sparsenvs_common PRIVATE opencv_calib3d)
target_compile_definitions(sparsenvs_render PUBLIC SPARSENVS_DEFAULT_WEIGHTS="${SPARSENVS_DEFAULT_WEIGHTS}"
                                                   SPARSENVS_INSTALLED_WEIGHTS_DIR="${SPARSENVS_INSTALLED_WEIGHTS_DIR}")
# The default weights are looked for in the source tree too (LocateWeights), so any directory works.
set_source_files_properties(weights.cc PROPERTIES COMPILE_DEFINITIONS "SPARSENVS_SOURCE_DIR=\"${CMAKE_SOURCE_DIR}\"")
