# pipeline/: the controllers. inspect needs no libtorch (the front binary serves it); the others drive π³ or the heads.
airalign_folder(pipeline TORCH_FREE inspect.cpp)
