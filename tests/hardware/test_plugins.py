"""Plant, output and pose-source classes of the user's own in a rig configuration (issue 20 item 1):
``"module:Class"`` from the configuration's folder or the Python path, installed ``softkoop.plants``
plug-ins, and the messages of a name that does not resolve."""
from __future__ import annotations

import textwrap

import numpy as np
import pytest

from softkoop.cli import EXIT_CONFIG, main
from softkoop.hardware import build_rig, read_recording
from softkoop.hardware.plugins import resolve_class

PLANT = textwrap.dedent('''
    import numpy as np

    class Lag2:
        """Two first-order lags with a saturation: a plant that is not in softkoop."""
        def __init__(self, Ts=0.1, pole=0.7):
            self.Ts, self.pole, self.n_inputs, self.n_outputs = Ts, pole, 2, 2
            self.u_bounds = (np.zeros(2), np.full(2, 5.0))
            self.y = np.zeros(2)
        def reset(self):
            self.y = np.zeros(2)
            return self.y.copy()
        def step(self, u):
            self.y = self.pole * self.y + 0.02 * np.tanh(np.asarray(u, float))
            return self.y.copy()

    class NoStep:
        Ts, n_inputs, n_outputs, u_bounds = 0.1, 1, 1, (np.zeros(1), np.ones(1))
        def reset(self):
            return np.zeros(1)
''')


def _write(tmp_path, plant: str, extra: str = "") -> str:
    (tmp_path / "my_plant.py").write_text(PLANT)
    cfg = tmp_path / "rig.toml"
    cfg.write_text(f'[rig]\nkind = "sim"\nplant = "{plant}"\nclock = "fake"\n{extra}'
                   f'[loop]\nduration = 1.0\nwatchdog_thread = false\n'
                   f'[collect]\noutput = "{(tmp_path / "c.sqlite").as_posix()}"\n')
    return str(cfg)


def test_a_plant_class_in_a_file_beside_the_configuration_drives_collect(tmp_path, monkeypatch):
    monkeypatch.chdir("/")                       # the folder comes from the configuration's path, not the cwd
    cfg = _write(tmp_path, "my_plant:Lag2", "plant_kwargs = { Ts = 0.05 }\n")
    assert main(["collect", cfg, "--no-progress"]) == 0
    r = read_recording(tmp_path / "c.sqlite")
    assert r["y"].shape == (20, 2) and np.ptp(r["y"], axis=0).min() > 0        # 1 s at 1 / 0.05 s


@pytest.mark.parametrize("plant, message", [
    ("MyArm", "rig.plant: unknown name 'MyArm'; expected one of ['FirstOrderLag', 'ThreeLinkArm', 'SoftArm'"),
    ("MyArm", '"module:Class" (e.g. "my_plant:MyArm"'),
    ("no_such_module:Arm", "rig.plant: no module 'no_such_module' importable from the configuration's folder"),
    ("my_plant:Missing", "rig.plant: module 'my_plant'"),
    ("my_plant:NoStep", "rig.plant (my_plant:NoStep): expected a softkoop.systems.Plant"),
    ("my_plant:Lag2\"\nplant_kwargs = { mass = 1.0 }\n#", "rig.plant_kwargs: my_plant:Lag2 refused {'mass': 1.0}"),
    ("my plant:Lag2", 'rig.plant: expected "module:Class"'),
])
def test_a_name_that_does_not_resolve_is_named_with_the_ways_to_add_one(tmp_path, caplog, plant, message):
    assert main(["collect", _write(tmp_path, plant), "--no-progress"]) == EXIT_CONFIG
    assert message in caplog.text and "Traceback" not in caplog.text
    assert not (tmp_path / "c.sqlite").exists()


def test_an_installed_softkoop_plants_entry_point_is_a_plant_name(tmp_path, monkeypatch):
    pkg = tmp_path / "site"
    (pkg / "arm_plugin").mkdir(parents=True)
    (pkg / "arm_plugin" / "__init__.py").write_text(PLANT)
    dist = pkg / "arm_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: arm-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[softkoop.plants]\nlag2 = arm_plugin:Lag2\n")
    monkeypatch.syspath_prepend(str(pkg))
    assert resolve_class("rig.plant", "lag2").__name__ == "Lag2"
    rig = build_rig({"rig": {"kind": "sim", "plant": "lag2", "clock": "fake"}})
    assert rig.plant.n_outputs == 2
    with pytest.raises(ValueError, match=r"'lag2'\] \(built-ins, installed softkoop.plants plug-ins\)"):
        build_rig({"rig": {"kind": "sim", "plant": "lag3"}})


DRIVER = textwrap.dedent('''
    import numpy as np
    from softkoop.hardware import Ack, Measurement

    LAST = {}

    class Valves:
        def __init__(self, calibration, gain=1.0):
            self.calibration, self.gain, self.u = calibration, gain, np.zeros(calibration.n_channels)
            LAST["out"] = self
        def open(self):
            self.u[:] = 0
        def write(self, volts, seq):
            self.u = np.asarray(volts, float).copy()
            return Ack(seq=seq, ok=True, volts=self.u.copy())
        def safe_state(self):
            self.u[:] = 0
        def close(self):
            self.safe_state()

    class Camera:
        def __init__(self, clock, n_outputs=2):
            self.clock, self.n_outputs, self.frame = clock, n_outputs, 0
        def open(self):
            pass
        def latest(self):
            self.frame += 1
            u = LAST["out"].u
            return Measurement(y=0.01 * u[:self.n_outputs], frame=self.frame, device_time=self.clock.now(),
                               receive_time=self.clock.now())
        def close(self):
            pass

    class NoWrite:
        def __init__(self, calibration, gain=1.0):
            self.calibration = calibration
''')


def _hw(tmp_path, output="my_driver:Valves", source="my_driver:Camera", extra=None):
    (tmp_path / "my_driver.py").write_text(DRIVER)
    return {"rig": {"kind": "hardware", "output": output, "channels": 2, "v_max": 5.0,
                    "output_kwargs": {"gain": 2.0}, **(extra or {})},
            "source": {"kind": source, "n_outputs": 2}}


def test_a_custom_output_driver_and_pose_source_on_a_hardware_rig(tmp_path):
    rig = build_rig(_hw(tmp_path), folder=tmp_path)
    assert type(rig.output).__name__ == "Valves" and rig.output.gain == 2.0
    assert type(rig.source).__name__ == "Camera" and rig.source.clock is rig.clock
    assert rig.output.calibration.n_channels == 2 and np.allclose(rig.output.calibration.v_max, 5.0)


@pytest.mark.parametrize("change, message", [
    ({"output": "my_driver:NoWrite"}, "rig.output: expected a softkoop.hardware.PressureOutput"),
    ({"source": "Kinect"}, "source.kind: unknown name 'Kinect'; expected one of ['natnet', 'udp', 'zmq']"),
    ({"extra": {"port": "/dev/ttyACM0"}}, "rig.port: belongs to the built-in serial regulator"),
    ({"output": "my_driver:Valves\0"}, 'rig.output: expected "module:Class"'),
])
def test_custom_hardware_classes_are_checked_before_anything_starts(tmp_path, change, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        build_rig(_hw(tmp_path, **change), folder=tmp_path)


@pytest.mark.timeout(60)
def test_a_custom_hardware_rig_collects_through_the_cli(tmp_path):
    (tmp_path / "my_driver.py").write_text(DRIVER)
    cfg = tmp_path / "hw.toml"
    cfg.write_text('[rig]\nkind = "hardware"\noutput = "my_driver:Valves"\nchannels = 2\nv_max = 5.0\n'
                   '[source]\nkind = "my_driver:Camera"\nn_outputs = 2\n'
                   '[loop]\nrate = 20.0\nduration = 0.5\nwatchdog_thread = false\nmax_consecutive_misses = 10\nmax_age = 10.0\n'
                   f'[collect]\noutput = "{(tmp_path / "c.sqlite").as_posix()}"\nramp_time = 0.1\n')
    assert main(["collect", str(cfg), "--no-progress"]) == 0
    r = read_recording(tmp_path / "c.sqlite")
    assert r["y"].shape[1] == 2 and 1 <= r["y"].shape[0] <= 10     # fewer rows when a loaded host skips periods
    assert r["y"].max() > 0                                         # the camera saw the valves' commands
