# What several stages share: stage bookkeeping, the photo folder, child processes, metrics, plots.
sparsenvs_library(sparsenvs_common colmap_runner.cc metrics.cc photos.cc plot.cc stage.cc)
target_link_libraries(sparsenvs_common PUBLIC sparsenvs_io PRIVATE opencv_imgcodecs)
