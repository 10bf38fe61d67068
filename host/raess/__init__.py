"""raess: the host side of the robot endoscope holder (paper 1: Zheng et al. 2018; paper 2: He et al. 2020)."""
