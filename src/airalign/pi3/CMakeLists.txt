# pi3/: configs, reading a config off a checkpoint, the checkpoint layout and the FLOP count need no libtorch (inspect
# and the front binary use them); the network does.
airalign_folder(pi3 TORCH_FREE config.cpp config_resolve.cpp flops.cpp layout.cpp)
