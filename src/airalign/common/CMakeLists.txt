# common/: errors, files, hashing, progress, the worker pool and the public types' text forms need no libtorch; the
# runtime (threads, devices, dtypes) and the machine report do.
airalign_folder(common TORCH_FREE error.cpp fs.cpp hash_cache.cpp parallel.cpp progress.cpp types.cpp)
