"""Simulated plants sharing the :class:`~softkoop.systems.base.Plant` interface."""
from .base import Plant
from .three_link import ThreeLinkArm, ThreeLinkParams

__all__ = ["Plant", "ThreeLinkArm", "ThreeLinkParams", "SoftArm", "SoftArmParams"]
from .soft_arm import SoftArm, SoftArmParams  # noqa: E402
