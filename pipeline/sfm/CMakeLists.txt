# Poses and intrinsics: sfm (COLMAP, the few-view solver), register, normalize, imports, exports.
sparsenvs_library(sparsenvs_sfm export.cc few_view_sfm.cc import.cc normalize.cc pose_error.cc prepare.cc register.cc sfm.cc video_frames.cc)
target_link_libraries(sparsenvs_sfm PUBLIC sparsenvs_common PRIVATE opencv_calib3d opencv_imgcodecs Ceres::ceres SQLite::SQLite3)
