# `train` (one process or data-parallel), `grow` and `average`.
sparsenvs_library(sparsenvs_train average.cc distributed.cc few_view_losses.cc grow.cc step_on_threads.cc train.cc train_log.cc train_options.cc)
# ProcessGroupGloo.hpp is only declared with these (Debian's LibTorch is built with c10d and Gloo).
set_source_files_properties(distributed.cc PROPERTIES COMPILE_DEFINITIONS "USE_DISTRIBUTED;USE_C10D_GLOO")
target_link_libraries(sparsenvs_train PUBLIC sparsenvs_render sparsenvs_common)
