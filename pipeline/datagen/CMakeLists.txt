# Training scenes the project makes itself: procedural scenes, furniture renders, the rasteriser.
sparsenvs_library(sparsenvs_datagen furniture.cc furniture_archive.cc furniture_catalogue.cc mesh.cc synth.cc)
target_link_libraries(sparsenvs_datagen PUBLIC sparsenvs_io PRIVATE opencv_imgcodecs assimp::assimp PkgConfig::LIBZIP)
