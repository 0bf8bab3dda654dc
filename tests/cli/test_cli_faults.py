"""A user's mistakes end in exit 64 with the key or file named, never a traceback (issue 21 items 5
and 11): hostile configurations, bad ``fit``/``evaluate``/``info`` arguments, outputs that would
replace an input, a loop rate that disagrees with the model; and a property-based sweep over
TOML values and argv of every subcommand."""
from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import numpy as np
import pytest

import softkoop as sk
from softkoop.cli import EXIT_CONFIG, main

RIG = '[rig]\nkind = "sim"\nplant = "ThreeLinkArm"\nclock = "fake"\n{rig}'
LOOP = '[loop]\nduration = 0.5\nwatchdog_thread = false\n{loop}'
COLLECT = RIG + LOOP + '[collect]\noutput = "c2.sqlite"\n'
RUN = RIG + LOOP + '[run]\nmodel = "m.npz"\nreference = "ref.npy"\noutput = "r.sqlite"\nhorizon = 5\n{run}'
HW = ('[rig]\nkind = "hardware"\nport = "/dev/ttyNOSUCHPORT0"\nchannels = 3\n{rig}[source]\nkind = "udp"\n{src}'
      + LOOP.replace("{loop}", "rate = 12.0\n") + '[collect]\noutput = "hw.sqlite"\n')


def _trajs(plant, n_trials=3, T=80, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_trials):
        y = [plant.reset()]
        lo, hi = plant.u_bounds
        u = rng.uniform(lo, hi, (T, plant.n_inputs))
        y += [plant.step(uk) for uk in u[:-1]]
        out.append(sk.Trajectory(np.arange(T) * plant.Ts, np.array(y), u))
    return out


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """A working folder: a recording, a 6-output model of ThreeLinkArm (20 Hz), a 2-output model, data."""
    d = tmp_path_factory.mktemp("ws")
    trajs = _trajs(sk.systems.ThreeLinkArm())
    sk.LinearKoopman(sk.Monomials(degree=1), n_delays=1).fit(trajs).save(d / "m.npz")
    sk.LinearKoopman(sk.Monomials(degree=1)).fit(_trajs(sk.systems.FirstOrderLag(2))).save(d / "m2.npz")
    np.save(d / "ref.npy", np.zeros((40, 6)))
    np.save(d / "ref2.npy", np.zeros((40, 2)))
    from softkoop.data.files import save_trajectory

    save_trajectory(d / "c.csv", trajs)
    lag3 = _trajs(sk.systems.FirstOrderLag(3), 1)[0]
    save_trajectory(d / "three.csv", lag3)
    text = (d / "c.csv").read_text().splitlines()
    (d / "ux.csv").write_text("\n".join([text[0].replace("u_0", "u_x")] + text[1:]) + "\n")
    db = sqlite3.connect(d / "foreign.sqlite")
    db.execute("CREATE TABLE people (name TEXT)")
    db.commit()
    db.close()
    cwd = os.getcwd()
    os.chdir(d)
    try:
        assert main(["collect", _toml(d, "rec.toml", COLLECT.format(rig="", loop="").replace("c2", "c")),
                     "--no-progress", "--set", "loop.duration=4.0"]) == 0
    finally:
        os.chdir(cwd)
    (d / "trunc.sqlite").write_bytes((d / "c.sqlite").read_bytes()[:1500])
    (d / "trunc.npz").write_bytes((d / "m.npz").read_bytes()[:300])
    (d / "adir").mkdir()
    os.symlink(d / "nowhere.sqlite", d / "dangling.sqlite")
    return d


def _toml(d: Path, name: str, text: str) -> str:
    (d / name).write_text(text)
    return str(d / name)


#: (id, command, configuration or argv, text the message must hold)
CASES = [
    ("channels 5000", "collect", COLLECT.format(rig="channels = 5000\n", loop=""), "rig.channels: expected an integer in [1, 32]"),
    ("plant n_channels 1e10", "collect", COLLECT.format(rig="plant_kwargs = { n_channels = 10000000000 }\n", loop="").replace("ThreeLinkArm", "FirstOrderLag"), "rig.plant_kwargs.n_channels: expected at most 1000"),
    ("plant with 700 channels", "collect", COLLECT.format(rig="plant_kwargs = { n_channels = 700 }\n", loop="").replace("ThreeLinkArm", "FirstOrderLag"), "rig: 700 channels and 700 outputs need 2112 recording columns"),
    ("collect at 24 Hz from a 20 Hz plant", "collect", COLLECT.format(rig="", loop="rate = 24.0\n"), "loop.rate: sample times disagree by more than 1 %: loop.rate = 24 Hz"),
    ("udp without n_outputs", "collect", HW.format(rig="", src=""), "source.n_outputs: a 'udp' source needs"),
    ("n_outputs 1e10", "collect", HW.format(rig="", src="n_outputs = 10000000000\n"), "source.n_outputs: expected an integer in [1, 1000]"),
    ("baud 1e20", "collect", HW.format(rig="baudrate = 100000000000000000000\n", src="n_outputs = 3\n"), "rig.baudrate: expected an integer in [50, 4000000]"),
    ("udp port 1e11", "collect", HW.format(rig="", src="n_outputs = 3\nport = 99999999999\n"), "source.port: expected an integer in [0, 65535]"),
    ("missing serial port", "collect", HW.format(rig="", src="n_outputs = 3\n"), "rig.port: cannot open the serial port '/dev/ttyNOSUCHPORT0'"),
    ("duration x rate 1e10", "collect", COLLECT.format(rig="", loop="").replace("0.5", "1e7"), "loop.duration: expected at most 10000000 ticks"),
    ("nesting 10000", "collect", COLLECT.format(rig="x = " + "[" * 10000 + "]" * 10000 + "\n", loop=""), "nests tables or arrays deeper"),
    ("nesting 40", "collect", COLLECT.format(rig="x = " + "[" * 40 + "]" * 40 + "\n", loop=""), "nested at most 16 deep"),
    ("faults dropout 2", "collect", COLLECT.format(rig="faults = { dropout = 2.0 }\n", loop=""), "rig.faults.dropout: expected a finite number >= 0 and <= 1"),
    ("faults unknown key", "collect", COLLECT.format(rig="faults = { latency = 2 }\n", loop=""), "rig.faults: unknown keys ['latency']"),
    ("collect onto its config", "collect", COLLECT.format(rig="", loop="").replace('"c2.sqlite"', '"cfg.toml"\noverwrite = true'), "cfg.toml' (config)"),
    ("run onto its model", "run", RUN.format(rig="", loop="", run="overwrite = true\n").replace('"r.sqlite"', '"m.npz"'), "which is the input 'm.npz' (run.model)"),
    ("run onto its reference", "run", RUN.format(rig="", loop="", run="overwrite = true\n").replace('"r.sqlite"', '"ref.npy"'), "(run.reference)"),
    ("run onto a folder", "run", RUN.format(rig="", loop="", run="").replace('"r.sqlite"', '"adir"'), "expected a file name, received the folder 'adir'"),
    ("run onto a dangling link", "run", RUN.format(rig="", loop="", run="").replace('"r.sqlite"', '"dangling.sqlite"'), "received a dangling symbolic link 'dangling.sqlite'"),
    ("loop.rate 24 Hz on a 20 Hz plant", "run", RUN.format(rig="", loop="rate = 24.0\n", run=""), "loop.rate: sample times disagree by more than 1 %: loop.rate = 24 Hz = 0.0416667 s (24 Hz); the plant's Ts (ThreeLinkArm) = 0.05 s (20 Hz)"),
    ("a 24 Hz plant for a 20 Hz model", "run", RUN.format(rig="plant_kwargs = { n_channels = 2, Ts = 0.0416667 }\n", loop="", run="").replace("ThreeLinkArm", "FirstOrderLag").replace('"m.npz"', '"m2.npz"').replace('"ref.npy"', '"ref2.npy"'), "loop.rate: sample times disagree by more than 1 %: the plant's rate 24 Hz (loop.rate not set) = 0.0416667 s (24 Hz); the model run.model = 'm2.npz' (its Ts_) = 0.05 s (20 Hz); set loop.rate = 20"),
    ("K-BMPC on a linear model", "run", RUN.format(rig="", loop="", run='controller = "K-BMPC"\n'), 'set controller = "K-MPC"'),
    ("--figure with an unknown suffix", "run", RUN.format(rig="", loop="", run='figure = "run.gif"\n'), "run.figure: expected a figure path ending in .png"),
    ("fit --degree 0", "fit", ["fit", "c.sqlite", "--degree", "0", "-o", "x.npz"], "--degree: expected an integer in [1, 10], received 0"),
    ("fit --delays 100000", "fit", ["fit", "c.sqlite", "--delays", "100000", "-o", "x.npz"], "--delays: expected an integer in [0, 1000]"),
    ("fit a foreign database", "fit", ["fit", "foreign.sqlite", "-o", "x.npz"], "foreign.sqlite"),
    ("fit a truncated database", "fit", ["fit", "trunc.sqlite", "-o", "x.npz"], "trunc.sqlite"),
    ("fit a CSV column u_x", "fit", ["fit", "ux.csv", "-o", "x.npz"], "column 'u_x'"),
    ("fit -o model onto model.npz", "fit", ["fit", "c.sqlite", "-o", "m"], "m.npz' exists; pass overwrite (--overwrite)"),
    ("fit -o <dir>", "fit", ["fit", "c.sqlite", "-o", "adir", "--overwrite"], "-o: expected a file name, received the folder 'adir'"),
    ("fit -o into a missing folder", "fit", ["fit", "c.sqlite", "-o", "no/x.npz"], "-o: expected an existing folder for 'no/x.npz', received a missing folder 'no'"),
    ("evaluate 2-output model on 3-output data", "evaluate", ["evaluate", "m2.npz", "three.csv"], "has 3 outputs and 3 inputs; the model"),
    ("evaluate --figure into a missing folder", "evaluate", ["evaluate", "m.npz", "c.sqlite", "--figure", "no/f.png"], "--figure: expected an existing folder for 'no/f.png', received a missing folder 'no'"),
    ("evaluate --figure .gif", "evaluate", ["evaluate", "m.npz", "c.sqlite", "--figure", "f.gif"], "--figure: expected a figure path ending in"),
    ("evaluate a truncated model", "evaluate", ["evaluate", "trunc.npz", "c.sqlite"], "trunc.npz"),
    ("info on a missing model", "info", ["info", "none.npz"], "model: expected a saved model file (.npz), received 'none.npz'"),
    ("--set without a key", "collect", ["--set", "horizon=3"], "--set: expected section.key=value"),
    ("--set run.horizon=0", "run", ["--set", "run.horizon=0"], "run.horizon: expected an integer >= 1, received 0"),
]


def argv_of(ws: Path, command: str, spec) -> list[str]:
    """The command line of one case (its configuration written to ``cfg.toml``)."""
    if isinstance(spec, str):
        argv = [command, _toml(ws, "cfg.toml", spec), "--no-progress"]
    elif spec[0] == "--set":
        base = (COLLECT if command == "collect" else RUN).format(rig="", loop="", run="")
        argv = [command, _toml(ws, "cfg.toml", base), "--no-progress", *spec]
    else:
        argv = list(spec)
    return argv


def exit_status(argv) -> int:
    """``main(argv)`` in this process (an escaping exception is a traceback: the test's failure)."""
    try:
        return main(argv)
    except SystemExit as exc:          # a usage error found by argparse
        return exc.code


def _files(d: Path) -> list[str]:
    """The folder's files; SQLite's -wal/-shm beside a database that was read are not outputs."""
    return sorted(p.name for p in d.iterdir() if not p.name.endswith(("-wal", "-shm")))


@pytest.mark.timeout(120)
@pytest.mark.parametrize("command, spec, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_users_mistake_exits_64_naming_the_key_or_file(ws, monkeypatch, caplog, capsys, command, spec, message):
    monkeypatch.chdir(ws)
    argv = argv_of(ws, command, spec)
    before = _files(ws)
    code = exit_status(argv)
    err = capsys.readouterr().err + caplog.text
    assert code == EXIT_CONFIG, err
    assert message in err and "Traceback" not in err
    assert _files(ws) == before                                      # nothing written, nothing replaced


def test_the_final_path_is_checked_and_an_existing_model_is_kept(ws, monkeypatch):
    monkeypatch.chdir(ws)
    data = (ws / "m.npz").read_bytes()
    assert main(["fit", "c.sqlite", "-o", "m", "--degree", "1"]) == EXIT_CONFIG
    assert (ws / "m.npz").read_bytes() == data


# -- property-based: any TOML value at any key, any option value, never a traceback -------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_NAME = st.text(alphabet="abcdefxyz_-.0123456789", min_size=1, max_size=8)
_SCALAR = st.one_of(st.integers(min_value=-2**70, max_value=2**70), st.sampled_from([0, 1, 2, 3, 24, 1000, -1]),
                    st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                    _NAME.map(lambda s: f'"{s}"'), st.sampled_from(['"K-BMPC"', '"K-NMPC"', '"fake"', '"udp"',
                                                                    '"SoftArm"', '"my:Arm"', '"spy://x"']))


def _literal(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(v), repr(v))
    return str(v)


_VALUE = st.recursive(_SCALAR.map(_literal), lambda inner: st.one_of(
    st.lists(inner, max_size=3).map(lambda xs: "[" + ", ".join(xs) + "]"),
    st.dictionaries(st.sampled_from(["a", "running", "input", "delay", "noise", "n_channels"]), inner,
                    max_size=2).map(lambda d: "{ " + ", ".join(f"{k} = {v}" for k, v in d.items()) + " }")),
    max_leaves=4)
_KEYS = {"collect": ["rig.kind", "rig.plant", "rig.plant_kwargs", "rig.channels", "rig.v_max", "rig.seed",
                     "rig.faults", "rig.faults.noise", "rig.faults.delay", "rig.clock", "rig.port", "loop.rate",
                     "loop.max_age", "loop.horizon", "loop.threaded_controller", "collect.ramp_time",
                     "collect.hold_time", "collect.stagger", "collect.seed", "collect.output", "source.kind",
                     "source.n_outputs", "bogus.key", "rig.full_scale"],
         "run": ["run.controller", "run.horizon", "run.weights", "run.weights.running", "run.output_selection",
                 "run.settle_time", "run.model", "run.reference", "run.figure", "run.output", "loop.rate",
                 "rig.plant", "rig.faults.nan", "rig.faults.stalled", "loop.solve_budget"]}
_OPTIONS = {"fit": ["--degree", "--delays", "--reduce", "--lam", "--validation", "--tol", "--max-iter",
                    "--time-unit", "--delimiter", "--columns", "--realization", "-o"],
            "evaluate": ["--train", "--figure", "--time-unit", "--delimiter", "--columns"]}
_ARG = st.one_of(_NAME, st.sampled_from(["0", "-1", "1e400", "nan", "2", "ms", "\\t", "y=x", "t=", "c.sqlite",
                                         "m.npz", "three.csv", "ux.csv", "trunc.sqlite", "adir", "f.png", "x.svg"]))
_SETTINGS = settings(max_examples=15, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _check(ws: Path, argv: list[str], caplog, capsys) -> None:
    outside = sorted(p.name for p in ws.parent.iterdir())
    code = exit_status(argv)
    err = capsys.readouterr().err + caplog.text
    caplog.clear()
    assert code in (0, 2, 3, 64), (argv, code, err[-2000:])
    assert "Traceback" not in err, (argv, err[-2000:])
    assert sorted(p.name for p in ws.parent.iterdir()) == outside, argv     # nothing outside the folder


@pytest.mark.timeout(300)
@pytest.mark.parametrize("command", ["collect", "run"])
def test_any_toml_value_at_any_key_ends_in_a_named_status(ws, monkeypatch, caplog, capsys, command):
    monkeypatch.chdir(ws)
    base = (COLLECT if command == "collect" else RUN).format(rig="", loop="", run="")
    cfg = _toml(ws, f"prop_{command}.toml", base.replace('"c2.sqlite"', '"prop.sqlite"').replace('"r.sqlite"', '"prop.sqlite"'))

    @_SETTINGS
    @given(st.lists(st.tuples(st.sampled_from(_KEYS[command]), _VALUE), min_size=1, max_size=3))
    def check(assignments):
        sets = [a for k, v in assignments for a in ("--set", f"{k}={v}")]
        _check(ws, [command, cfg, "--no-progress", "--duration", "0.5", "--overwrite", *sets], caplog, capsys)

    check()


@pytest.mark.timeout(300)
@pytest.mark.parametrize("command", ["fit", "evaluate", "info", "recording"])
def test_any_argv_of_the_file_commands_ends_in_a_named_status(ws, monkeypatch, caplog, capsys, command):
    monkeypatch.chdir(ws)
    lead = {"fit": ["fit", "c.sqlite", "-o", "prop.npz", "--overwrite", "--degree", "1"],
            "evaluate": ["evaluate", "m.npz", "c.sqlite"], "info": ["info"], "recording": ["recording", "export"]}[command]

    @_SETTINGS
    @given(st.lists(st.tuples(st.sampled_from(_OPTIONS.get(command, ["", "-o"])), _ARG), max_size=3),
           st.lists(_ARG, max_size=2))
    def check(options, positional):
        argv = [*lead, *positional, *[a for k, v in options for a in ((k, v) if k else (v,))]]
        _check(ws, argv, caplog, capsys)

    check()
