# The evaluation protocol on LLFF and Blender scenes, and `bench` (speed against error).
sparsenvs_library(sparsenvs_eval bench.cc evaluate.cc model_info.cc protocol.cc)
# The default weights are looked for in the source tree too (LocateWeights), so any directory works.
set_source_files_properties(protocol.cc PROPERTIES COMPILE_DEFINITIONS "SPARSENVS_SOURCE_DIR=\"${CMAKE_SOURCE_DIR}\"")
target_link_libraries(sparsenvs_eval PUBLIC sparsenvs_render sparsenvs_common)
