# The stages, one library per folder. Dependencies point one way (docs/design.md §1):
#   common -> io;  sfm -> common;  datagen -> io;  render -> model, common;
#   train -> render;  eval -> render;  stages -> sfm, train;  cli -> all.
# common, sfm and datagen do not include LibTorch.
# (sparsenvs_library: the top-level CMakeLists.txt.)

add_subdirectory(common)
add_subdirectory(sfm)
add_subdirectory(datagen)
add_subdirectory(render)
add_subdirectory(train)
add_subdirectory(eval)
add_subdirectory(stages)
add_subdirectory(cli)
