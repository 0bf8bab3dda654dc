"""The hardware interface: the thesis's rigs behind small interfaces, with loopback emulators.

- Interfaces (:mod:`.interfaces`): a pressure output, a pose source, a clock (:mod:`.clock`).
- Outputs: :class:`SerialRegulator` (the wire format of :mod:`.wire`, documented in
  ``book/hardware_protocol.md``), tested against :class:`FakeFirmware` on a pty.
- Pose sources: :class:`NatNetSource` (OptiTrack), tested against :class:`FakeNatNetServer`, and
  :class:`UdpPoseSource` / :class:`ZmqPoseSource` for other trackers (a webcam laser-dot tracker, a PhaseSpace bridge).
- Simulation: :class:`SimRig` (a plant behind both interfaces, with a fault injector) and
  :class:`PlantEmulator` (a plant between the fake firmware and the fake NatNet server).
- The fixed-rate :class:`ControlLoop` with its :class:`SafetyFilter`, :class:`Watchdog` and clock
  check (:class:`ClockGuard`); crash-safe recording (:class:`Recorder`, :func:`to_trajectories`,
  :func:`export_recording`; a full disk is a :class:`StorageError`); one owner per serial port and
  per recording (:mod:`.locks`: a second one gets :class:`ResourceBusy`);
  :class:`Playback` for data collection; rigs from configuration (:func:`build_rig`, checked by
  :mod:`.config`); staged faults (:class:`FaultSchedule`); recordings to models (:mod:`.workflow`,
  behind ``softkoop fit`` / ``softkoop evaluate``).
"""
from .clock import ClockGuard, FakeClock, MonotonicClock
from .fake_firmware import FakeFirmware
from .fake_natnet import FakeNatNetServer
from .faults import FaultEvent, FaultSchedule, SlowController
from .interfaces import Ack, Clock, HardwareFault, Measurement, PoseSource, PressureCalibration, PressureOutput
from .locks import ResourceBusy
from .loop import ControlLoop, LoopReport, LoopSettings, LoopStatus
from .natnet_source import NatNetSource
from .playback import Playback
from .recording import Recorder, StorageError, export_recording, read_recording, read_sidecar, to_trajectories
from .rigs import Rig, build_rig
from .safety import Fault, SafetyFilter, SafetyResult
from .serial_regulator import SerialRegulator
from .simrig import FaultSpec, PlantEmulator, SimRig
from .udp_source import UdpPoseSource, ZmqPoseSource, encode_pose
from .watchdog import Watchdog

__all__ = ["ClockGuard", "FakeClock", "MonotonicClock", "FakeFirmware", "FakeNatNetServer", "FaultEvent",
           "FaultSchedule", "SlowController", "Ack", "Clock", "HardwareFault", "Measurement", "PoseSource",
           "PressureCalibration", "PressureOutput", "ResourceBusy", "ControlLoop", "LoopReport", "LoopSettings",
           "LoopStatus", "NatNetSource", "Playback", "Recorder", "StorageError", "export_recording", "read_recording",
           "read_sidecar", "to_trajectories", "Rig", "build_rig", "Fault", "SafetyFilter", "SafetyResult",
           "SerialRegulator", "FaultSpec", "PlantEmulator", "SimRig", "UdpPoseSource", "ZmqPoseSource", "encode_pose",
           "Watchdog"]
