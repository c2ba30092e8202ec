# align/: the heads, losses, folds, ensemble and checkpoints, all on libtorch.
airalign_folder(align)
