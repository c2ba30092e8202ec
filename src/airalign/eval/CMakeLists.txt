# eval/: the metric, predictions and reports, all without libtorch.
airalign_folder(eval ALL_TORCH_FREE)
