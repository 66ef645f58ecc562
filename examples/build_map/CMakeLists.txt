# examples/build_map: a shell scenario (run.sh) around the mapbuilder CLI; nothing to compile.
# `ctest -R examples/build_map` is not registered: the run needs the caliterra data set and minutes.
