"""gripstate: joint-state estimation for the underactuated Robotiq 3-Finger Adaptive Gripper."""

from gripstate.hand import ROBOTIQ_3F, Finger, Hand, Joint

__version__ = "0.1.0"
__all__ = ["Finger", "Hand", "Joint", "ROBOTIQ_3F", "__version__"]
