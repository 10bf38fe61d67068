"""Simulated NDI Polaris tracker (Vicra on a pty, Vega on TCP) speaking the Combined API subset that
scikit-surgerynditracker / ndicapi use (docs/protocols.md, "NDI Combined API").

In-process use (the world)::

    sim = NDISim(pose_source=world.tool_pose, noise_rms_mm=0.25, rate_hz=20)
    with PtyTransport(sim, "run/ndi.pty") as link:   # or TcpTransport(sim, "127.0.0.2", 8765)
        ...

The client must live in another process: ndicapi holds the GIL during its calls.
"""

from raess_sim.ndi.device import MODELS, Measurement, Model, NDISim, Occlusion
from raess_sim.ndi.poses import DEFAULT_TOOLS, VEGA_VOLUME, VICRA_VOLUME, MeasurementVolume, default_pose_source
from raess_sim.ndi.session import Session
from raess_sim.ndi.transport import PtyTransport, TcpTransport

__all__ = [
    "DEFAULT_TOOLS",
    "MODELS",
    "VEGA_VOLUME",
    "VICRA_VOLUME",
    "Measurement",
    "MeasurementVolume",
    "Model",
    "NDISim",
    "Occlusion",
    "PtyTransport",
    "Session",
    "TcpTransport",
    "default_pose_source",
]
