"""The Drake grasp-trial simulator, its protocols and the grasp metrics."""

from dexgrasp_system.sim.protocol import PROTOCOL_NAMES, Protocol, load_protocol

__all__ = ["PROTOCOL_NAMES", "Protocol", "load_protocol"]
