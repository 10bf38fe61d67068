"""Guided procedures before tracking: clear the power-on stop, register tracker to robot, fit the nostril."""
