"""Clients of the real devices (UR5 over ur-rtde, NDI tracker over scikit-surgerynditracker)."""
