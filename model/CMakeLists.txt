# sparsenvs_model: the network, the volume renderer and the splat rasteriser. LibTorch only; no files, no io.
add_library(sparsenvs_model
  attention.cc
  bilinear.cc
  blas.cc
  cost.cc
  feature_net.cc
  fused_heads.cc
  fused_kernels.cc
  network.cc
  network_config.cc
  precision.cc
  renderer.cc
  sampling.cc
  small_attention.cc
  splat_project.cc
  splat_raster.cc
  splats.cc
  volume_rendering.cc
)
target_include_directories(sparsenvs_model PUBLIC ${CMAKE_SOURCE_DIR})
target_include_directories(sparsenvs_model SYSTEM PUBLIC ${TORCH_INCLUDE_DIRS})
target_compile_options(sparsenvs_model PRIVATE ${SPARSENVS_WARNINGS})
target_link_libraries(sparsenvs_model PUBLIC ${TORCH_LIBRARIES} OpenMP::OpenMP_CXX PRIVATE ${CMAKE_DL_LIBS})

# Debian's Ceres exports ATLAS's libf77blas.so and libatlas.so on its link interface, so every
# binary that links Ceres names libf77blas.so.3 among its own dependencies. The dynamic linker
# then binds LibTorch's sgemm_ to ATLAS (found first, breadth-first) instead of the OpenBLAS that
# LibTorch's libblas.so.3 resolves to. Naming OpenBLAS right after LibTorch, ahead of Ceres, makes
# it the first provider of the BLAS symbols: training steps took half the time (40 steps of the
# shipped run: 25-27 s against 49-51 s). tests/model/blas_test.cc checks which one wins.
find_library(SPARSENVS_OPENBLAS NAMES libopenblas.so.0 openblas
  PATHS /usr/lib/x86_64-linux-gnu/openblas-pthread /usr/lib/x86_64-linux-gnu)
# sparsenvs_blas carries it as a link option, which CMake puts ahead of every library on the link
# line (a link item would be ordered after the libraries that depend on it, Ceres's among them in
# a binary that links both), so OpenBLAS is the first BLAS in every executable's DT_NEEDED.
add_library(sparsenvs_blas INTERFACE)
target_link_libraries(sparsenvs_model PUBLIC sparsenvs_blas)
if(SPARSENVS_OPENBLAS)
  target_link_options(sparsenvs_blas INTERFACE "LINKER:--push-state,--no-as-needed,${SPARSENVS_OPENBLAS},--pop-state")
else()
  message(WARNING "OpenBLAS not found (Debian: libopenblas0-pthread): LibTorch may run on a slower BLAS")
endif()
