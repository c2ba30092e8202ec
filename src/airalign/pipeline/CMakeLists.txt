# pipeline/: the controllers. evaluate and inspect need no libtorch (the front binary serves them); the others drive π³ or the heads.
airalign_folder(pipeline TORCH_FREE evaluate.cpp inspect.cpp)
