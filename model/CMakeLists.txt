# sparsenvs_model: the network and the volume renderer. LibTorch only; no files, no io.
add_library(sparsenvs_model
  attention.cc
  cost.cc
  feature_net.cc
  network.cc
  renderer.cc
  sampling.cc
  small_attention.cc
  volume_rendering.cc
)
target_include_directories(sparsenvs_model PUBLIC ${CMAKE_SOURCE_DIR})
target_include_directories(sparsenvs_model SYSTEM PUBLIC ${TORCH_INCLUDE_DIRS})
target_compile_options(sparsenvs_model PRIVATE ${SPARSENVS_WARNINGS})
target_link_libraries(sparsenvs_model PUBLIC ${TORCH_LIBRARIES})
