"""Simulated UR5 (CB3 3.15 / e-Series 5.11): kinematics, servo model, RTDE, dashboard and script ports."""

from raess_sim.ur5.controller import HOME_Q, Event, StopDecelerations, URController
from raess_sim.ur5.kinematics import UR5Kinematics
from raess_sim.ur5.sim import VERSIONS, UR5Sim

__all__ = ["HOME_Q", "VERSIONS", "Event", "StopDecelerations", "UR5Kinematics", "UR5Sim", "URController"]
