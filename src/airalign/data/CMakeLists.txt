# data/: the PairUAV tree (labels, scan, index cache, subsampling, check) needs no libtorch; the synthetic scenes
# (rendered as tensors, written as images) do.
airalign_folder(data TORCH_FREE
  check.cpp folder_listing.cpp image_paths.cpp index_cache.cpp index_cache_files.cpp labels.cpp pair_order.cpp
  pairuav.cpp scene_scan.cpp subsample.cpp)
