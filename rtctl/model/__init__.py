"""The platform model: geometry, kinematics, 13-body dynamics. Pure: arrays in, arrays out.

``Platform(config)`` is the Python API (:mod:`rtctl.model.platform`); the compiled kernels that
the 1 kHz paths call are in :mod:`rtctl.model.kernels`.
"""

from .platform import POSE_NAMES, VELOCITY_NAMES, FKResult, ModelInputError, Platform

__all__ = ["Platform", "FKResult", "ModelInputError", "POSE_NAMES", "VELOCITY_NAMES"]
