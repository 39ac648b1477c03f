# The stages, one library per folder. Dependencies point one way (docs/design.md §1):
#   common -> io;  sfm -> common;  datagen -> io;  render -> model, common;
#   train -> render;  eval -> render;  stages -> sfm, train;  cli -> all.
# common, sfm and datagen do not include LibTorch.
function(sparsenvs_library name)
  add_library(${name} ${ARGN})
  target_compile_options(${name} PRIVATE ${SPARSENVS_WARNINGS})
endfunction()

add_subdirectory(common)
add_subdirectory(sfm)
add_subdirectory(datagen)
add_subdirectory(render)
add_subdirectory(train)
add_subdirectory(eval)
add_subdirectory(stages)
add_subdirectory(cli)
