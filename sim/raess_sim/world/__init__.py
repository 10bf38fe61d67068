"""The simulated operating room's world: surgeon hand, nasal phantom, tissue force, IMU, pedals."""
