"""Scenarios on the whole simulated OR (paper 1's experiments) and their reports."""
