"""raess_sim: the simulated operating room (world, UR5, NDI tracker, sim-I/O)."""
