# io/: JSON and the safetensors reader need no libtorch; images, tensors from files and video do.
airalign_folder(io TORCH_FREE json.cpp safetensors_file.cpp)
