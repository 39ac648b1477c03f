# The evaluation protocol on LLFF and Blender scenes, and `bench` (speed against error).
sparsenvs_library(sparsenvs_eval bench.cc depth_points.cc evaluate.cc model_info.cc protocol.cc)
target_link_libraries(sparsenvs_eval PUBLIC sparsenvs_render sparsenvs_common)
