"""The ``softkoop`` command's configuration checks, help text and recording export (issue 12 sec. 7,
issue 13 row 18; the rows themselves are in test_fault_injection.py)."""
from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from softkoop.cli import EXAMPLES, EXIT_CONFIG, main
from softkoop.hardware.config import ConfigError, check_section, load_reference, loop_settings

SIM = """
[rig]
kind = "sim"
plant = "ThreeLinkArm"
clock = "fake"
[loop]
duration = 0.5
watchdog_thread = false
[collect]
output = "{out}"
"""


def _cfg(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("text, message", [
    (SIM + "[bogus]\nx = 1\n", "config: unknown table [bogus]"),
    (SIM.replace("[collect]", "[collect]\nramp = 2.0"), "collect: unknown keys ['ramp']"),
    (SIM.replace('clock = "fake"', 'clock = "fake"\ncolour = "red"'), "rig: unknown keys ['colour']"),
    (SIM.replace("duration = 0.5", "duration = '5'"), "loop.duration: expected a finite number > 0"),
    (SIM.replace("duration = 0.5", "duration = 0.5\nmax_consecutive_errors = 0"),
     "loop.max_consecutive_errors: expected an integer >= 1, received 0"),
    (SIM.replace("duration = 0.5", "duration = 0.5\nmax_age = -1.0"), "loop.max_age: expected a finite number > 0"),
    (SIM.replace("[collect]", "[collect]\nhold_time = [2.0, 1.0]"), "collect.hold_time: expected min <= max"),
    (SIM + "not toml ===", "is not valid TOML"),
])
def test_bad_configurations_name_the_key(tmp_path, caplog, text, message):
    text = text.replace("{out}", (tmp_path / "o.sqlite").as_posix())
    assert main(["collect", _cfg(tmp_path, text), "--no-progress"]) == EXIT_CONFIG
    assert message in caplog.text


def test_missing_file_and_existing_output(tmp_path, caplog):
    assert main(["collect", str(tmp_path / "nope.toml")]) == EXIT_CONFIG
    assert "config: expected a TOML file" in caplog.text and "no such file" in caplog.text
    out = tmp_path / "o.sqlite"
    out.write_bytes(b"")
    caplog.clear()
    assert main(["collect", _cfg(tmp_path, SIM.format(out=out.as_posix())), "--no-progress"]) == EXIT_CONFIG
    assert "(--overwrite) to replace it" in caplog.text and "overwrite=True" not in caplog.text
    caplog.clear()
    assert main(["collect", _cfg(tmp_path, SIM.format(out=(tmp_path / "o.json").as_posix()))]) == EXIT_CONFIG
    assert "not ending in .json" in caplog.text


def test_config_helpers_refuse_what_toml_can_express():
    with pytest.raises(ConfigError, match="loop.watchdog_thread: expected true or false, received 1"):
        loop_settings({"watchdog_thread": 1})
    with pytest.raises(ConfigError, match="loop.max_missing_acks: expected an integer >= 1, received 2.5"):
        loop_settings({"max_missing_acks": 2.5})
    with pytest.raises(ConfigError, match="loop.rate: expected a finite number > 0 and <= 10000 .Hz., received True"):
        loop_settings({"rate": True})
    s, rate, duration = loop_settings({"rate": 12.0, "duration": 3.0, "horizon": 5, "threaded_controller": False})
    assert (rate, duration, s.horizon, s.threaded_controller) == (12.0, 3.0, 5, False)
    with pytest.raises(ConfigError, match=r"run.controller: expected one of \['K-MPC', 'K-BMPC', 'K-NMPC'\]"):
        check_section("run", {"model": "m", "reference": "r", "controller": "PID"})
    with pytest.raises(ConfigError, match="run.weights.input: expected finite numbers >= 0"):
        check_section("run", {"model": "m", "reference": "r", "weights": {"input": -1.0}})
    with pytest.raises(ConfigError, match="run.model: required"):
        check_section("run", {"reference": "r"}, required=("model", "reference"))


def test_reference_files_are_checked(tmp_path):
    np.savetxt(tmp_path / "r.csv", np.ones((4, 2)), delimiter=",")
    assert load_reference("run.reference", tmp_path / "r.csv", 2).shape == (4, 2)
    with pytest.raises(ConfigError, match="expected 3 columns .the tracked outputs., received 2"):
        load_reference("run.reference", tmp_path / "r.csv", 3)
    ref = np.ones((4, 2))
    ref[1, 1] = np.inf
    np.save(tmp_path / "r.npy", ref)
    with pytest.raises(ConfigError, match="received 1 NaN or infinite entries of 8"):
        load_reference("run.reference", tmp_path / "r.npy")
    np.save(tmp_path / "s.npy", np.array(["a", "b"]))
    with pytest.raises(ConfigError, match="expected real numbers"):
        load_reference("run.reference", tmp_path / "s.npy")
    with pytest.raises(ConfigError, match="no such file"):
        load_reference("run.reference", tmp_path / "missing.npy")


@pytest.mark.parametrize("argv", [[], ["collect"], ["run"]], ids=["softkoop", "collect", "run"])
def test_every_exit_status_is_documented_in_the_help_and_the_module_docstring(argv, capsys):
    import re

    import softkoop.cli as cli

    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    help_text = capsys.readouterr().out
    codes = {0, cli.EXIT_FAULT, cli.EXIT_COMPLETED_WITH_FAULTS, cli.EXIT_CONFIG, 130, 143, 129}
    assert len(codes) == 7                                   # no two outcomes share a status
    for code in codes:
        assert re.search(rf"^  {code}\b", help_text, re.M) or f" {code} SIG" in help_text, code
        assert re.search(rf"^{code}\s", cli.__doc__, re.M), code
    assert "completed with faults" in help_text and "completed with faults" in cli.__doc__


@pytest.mark.parametrize("argv", [["collect"], ["run", "a.toml", "--no-such-option"], ["fly"],
                                  ["fit", "r.sqlite", "--realization", "quadratic"]],
                         ids=["missing-config", "unknown-option", "unknown-command", "bad-choice"])
def test_a_command_line_usage_error_exits_64_not_the_fault_status(argv, capsys):
    import softkoop.cli as cli

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == cli.EXIT_CONFIG == 64 != cli.EXIT_FAULT
    err = capsys.readouterr().err
    assert err.startswith("usage: softkoop") and "error:" in err


def test_help_shows_a_minimal_toml_per_command_and_python_m_works():
    out = subprocess.run([sys.executable, "-m", "softkoop", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    for name in ("collect", "run"):
        assert f"softkoop {name} CONFIG.toml" in out.stdout
    sub = subprocess.run([sys.executable, "-m", "softkoop", "run", "--help"], capture_output=True, text=True,
                         timeout=60)
    assert 'controller = "K-MPC"' in sub.stdout and "[run]" in sub.stdout
    import tomllib

    for text in EXAMPLES.values():                   # the examples are valid TOML
        assert tomllib.loads(text)["rig"]["kind"] == "sim"


def test_recording_export_reports_a_missing_file(tmp_path, caplog):
    assert main(["recording", "export", str(tmp_path / "none.sqlite")]) == EXIT_CONFIG
    assert "no recording at" in caplog.text


@pytest.mark.timeout(120)
def test_collect_fit_evaluate_run_through_the_cli_on_the_simulated_rig(tmp_path, capsys):
    """The new-robot workflow without Python (issue 12 sec. 7): every step is a `softkoop` command."""
    rig = '[rig]\nkind = "sim"\nplant = "ThreeLinkArm"\nclock = "fake"\n'
    c = _cfg(tmp_path, rig + f'[loop]\nduration = 20.0\nwatchdog_thread = false\n[collect]\noutput = '
                            f'"{(tmp_path / "c.sqlite").as_posix()}"\nramp_time = 1.0\nstagger = 0.3\nseed = 3\n')
    assert main(["collect", c, "--no-progress"]) == 0
    model = tmp_path / "m.npz"
    assert main(["fit", str(tmp_path / "c.sqlite"), "--realization", "linear", "--degree", "1", "--delays", "1",
                 "-o", str(model)]) == 0
    fit_out = capsys.readouterr().out
    assert "validation error" in fit_out and "rank" in fit_out and model.exists()
    assert re.search(r"^Ts +0.05 s \(20 Hz\)$", fit_out, re.M), fit_out        # Ts in s (ThreeLinkArm)
    assert main(["fit", str(tmp_path / "c.sqlite"), "-o", str(model)]) == EXIT_CONFIG     # exists: --overwrite
    assert main(["evaluate", str(model), str(tmp_path / "c.sqlite"), "--train", str(tmp_path / "c.sqlite"),
                 "--figure", str(tmp_path / "roll.png")]) == 0
    table = capsys.readouterr().out
    assert "state space (order 4)" in table and "ARX" in table and (tmp_path / "roll.png").stat().st_size > 1000
    from softkoop.hardware import read_recording

    y = read_recording(tmp_path / "c.sqlite")["y"]
    target = y[100]
    np.save(tmp_path / "ref.npy", np.tile(target, (200, 1)))
    r = _cfg(tmp_path, rig + f'[loop]\nduration = 4.0\nwatchdog_thread = false\n[run]\ncontroller = "K-MPC"\n'
                            f'model = "{model.as_posix()}"\nreference = "{(tmp_path / "ref.npy").as_posix()}"\n'
                            f'output = "{(tmp_path / "r.sqlite").as_posix()}"\nhorizon = 10\n'
                            'weights = { running = 10.0, input = 0.001 }\n')
    assert main(["run", r, "--no-progress"]) == 0
    rr = read_recording(tmp_path / "r.sqlite")["y"]
    assert np.linalg.norm(rr[-1] - target) < 0.5 * np.linalg.norm(rr[0] - target)   # it tracked the target
    r2 = r.replace("c.toml", "c2.toml")
    text2 = open(r).read().replace('"K-MPC"', '"K-BMPC"').replace("r.sqlite", "r2.sqlite")
    open(r2, "w").write(text2)
    assert main(["run", r2, "--no-progress"]) == EXIT_CONFIG       # a linear model cannot drive K-BMPC


def test_signals_ignored_at_start_stay_ignored_and_the_others_interrupt(caplog):
    """`signals_as_interrupts`: SIGINT, SIGTERM and SIGHUP raise SignalInterrupt (exit 128 + n); one
    inherited as ignored (nohup: SIGHUP) stays ignored and is named in a warning; on exit the previous
    handlers are back."""
    import logging
    import signal

    from softkoop.cli import SignalInterrupt, signals_as_interrupts

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        with caplog.at_level(logging.WARNING, logger="softkoop.cli"), signals_as_interrupts():
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
            signal.raise_signal(signal.SIGHUP)                 # ignored: nothing happens
            for s in (signal.SIGINT, signal.SIGTERM):
                with pytest.raises(SignalInterrupt) as info:
                    signal.raise_signal(s)
                assert info.value.signum == s and info.value.signal_name == signal.Signals(s).name
        assert "SIGHUP is ignored" in caplog.text and "stop it with SIGINT or SIGTERM" in caplog.text
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) == saved[signal.SIGINT]
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
