# The stages after normalize: infer, finetune, render, eval, and `run`, which chains them all.
sparsenvs_library(sparsenvs_stages camera_path.cc eval_stage.cc finetune.cc finetune_data.cc infer.cc render_stage.cc report.cc run.cc splat_bench.cc splat_export.cc splat_finetune.cc splat_fit.cc splat_ply.cc splat_viewer.cc splat_views.cc stage_inputs.cc)
target_link_libraries(sparsenvs_stages PUBLIC sparsenvs_sfm sparsenvs_train)
