# features/: reading a feature store's files (eval, the public store reader) needs no libtorch; the feature engine and
# the store's tensors do.
airalign_folder(features TORCH_FREE store_public.cpp store_read.cpp)
