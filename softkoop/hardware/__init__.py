"""The hardware interface: the thesis's rigs behind small interfaces, with loopback emulators.

Interfaces (:mod:`.interfaces`): a pressure output, a pose source, a clock. Backends: a simulated
plant (:class:`SimRig`), pressure regulators on a serial port (:class:`SerialRegulator`, tested
against :class:`FakeFirmware` on a pty), OptiTrack NatNet (:class:`NatNetSource`, tested against
:class:`FakeNatNetServer`) and a generic UDP pose stream (:class:`UdpPoseSource`). The fixed-rate
:class:`ControlLoop` with its :class:`SafetyFilter` and :class:`Watchdog`, and crash-safe
recording (:class:`Recorder`, :func:`to_trajectories`).
"""
from .clock import FakeClock, MonotonicClock
from .fake_firmware import FakeFirmware
from .fake_natnet import FakeNatNetServer
from .interfaces import Ack, Clock, HardwareFault, Measurement, PoseSource, PressureCalibration, PressureOutput
from .loop import ControlLoop, LoopReport, LoopSettings, LoopStatus
from .natnet_source import NatNetSource
from .recording import Recorder, read_recording, read_sidecar, to_trajectories
from .safety import Fault, SafetyFilter, SafetyResult
from .serial_regulator import SerialRegulator
from .simrig import FaultSpec, PlantEmulator, SimRig
from .udp_source import UdpPoseSource, encode_pose
from .watchdog import Watchdog

__all__ = ["FakeClock", "MonotonicClock", "FakeFirmware", "FakeNatNetServer", "Ack", "Clock", "HardwareFault",
           "Measurement", "PoseSource", "PressureCalibration", "PressureOutput", "ControlLoop", "LoopReport",
           "LoopSettings", "LoopStatus", "NatNetSource", "Recorder", "read_recording", "read_sidecar",
           "to_trajectories", "Fault", "SafetyFilter", "SafetyResult", "SerialRegulator", "FaultSpec",
           "PlantEmulator", "SimRig", "UdpPoseSource", "encode_pose", "Watchdog"]
