# The network applied to scenes: scenes as tensors, checkpoint files, images rendered in tiles.
sparsenvs_library(sparsenvs_render checkpoint.cc render_image.cc tensor_bridge.cc training_data.cc)
target_link_libraries(sparsenvs_render PUBLIC sparsenvs_io sparsenvs_model PRIVATE opencv_calib3d)
