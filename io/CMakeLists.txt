# sparsenvs_io: files and formats. No LibTorch here.
add_library(sparsenvs_io
  atomic_file.cc
  camera.cc
  colmap_model.cc
  depth_io.cc
  digest.cc
  exif.cc
  gif.cc
  json_file.cc
  image_io.cc
  llff.cc
  npy.cc
  scene.cc
  transforms_json.cc
  workspace.cc
)
target_include_directories(sparsenvs_io PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_include_directories(sparsenvs_io SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_options(sparsenvs_io PRIVATE ${SPARSENVS_WARNINGS})
target_link_libraries(sparsenvs_io
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json opencv_core opencv_imgproc
  PRIVATE opencv_imgcodecs PkgConfig::EXIV2)
