"""What the commands report and the conventions they follow (issue 20 items 4 and 5): run's tracking
summary and figure, ``softkoop info``, ``--set``/``--seed``, progress only on a terminal, fit's units,
diverged fits, L1 options, plain-text help, evaluate's labels, trajectory-file options."""
from __future__ import annotations

import logging
import re

import numpy as np
import pytest

import softkoop as sk
from softkoop.cli import main
from softkoop.hardware import read_recording, read_sidecar

RIG = '[rig]\nkind = "sim"\nplant = "ThreeLinkArm"\nclock = "fake"\n'


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """A recording of ThreeLinkArm, a linear model fitted on it by the CLI, a reference."""
    d = tmp_path_factory.mktemp("report")
    (d / "c.toml").write_text(RIG + f'[loop]\nduration = 12.0\nwatchdog_thread = false\n[collect]\noutput = '
                                    f'"{(d / "c.sqlite").as_posix()}"\nramp_time = 1.0\nstagger = 0.3\nseed = 3\n')
    assert main(["collect", str(d / "c.toml"), "--no-progress"]) == 0
    assert main(["fit", str(d / "c.sqlite"), "--degree", "1", "-o", str(d / "m")]) == 0
    y = read_recording(d / "c.sqlite")["y"]
    np.save(d / "ref.npy", np.tile(y[100], (120, 1)))
    (d / "r.toml").write_text(RIG + f'[loop]\nduration = 3.0\nwatchdog_thread = false\n[run]\ncontroller = "K-MPC"\n'
                                    f'model = "{(d / "m.npz").as_posix()}"\nreference = "{(d / "ref.npy").as_posix()}"\n'
                                    f'output = "{(d / "r.sqlite").as_posix()}"\nhorizon = 10\noverwrite = true\n'
                                    'weights = { running = 10.0, input = 0.001 }\n')
    return d


def test_run_prints_its_tracking_error_solve_times_and_faults_and_draws_the_figure(ws, capsys):
    assert main(["run", str(ws / "r.toml"), "--no-progress", "--set", "run.settle_time=0.5",
                 "--figure", str(ws / "run.svg")]) == 0
    out = capsys.readouterr().out
    m = re.search(r"^tracking error +mean ([\d.e-]+) m, RMS ([\d.e-]+) m \((\d+) of (\d+) ticks, after 0.5 s", out, re.M)
    assert m, out
    rec = read_recording(ws / "r.sqlite")
    ref = np.load(ws / "ref.npy")
    e = np.linalg.norm(rec["y"][10:] - ref[10:len(rec["y"])], axis=1)        # 0.5 s at 20 Hz not scored
    assert float(m.group(1)) == pytest.approx(e.mean(), rel=1e-3)
    assert float(m.group(2)) == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-3)
    assert (int(m.group(3)), int(m.group(4))) == (len(e), len(rec["y"]))
    assert re.search(r"^solve time \(wall\) +median [\d.]+ ms, p95 [\d.]+ ms$", out, re.M)
    assert re.search(r"^solve time \(CPU\) +median [\d.]+ ms, p95 [\d.]+ ms$", out, re.M)
    assert re.search(r"^faults +none$", out, re.M)
    svg = (ws / "run.svg").read_text()
    assert svg.startswith("<?xml") and "reference" in svg and "measured" in svg


def test_info_describes_a_saved_model(ws, capsys):
    assert main(["info", str(ws / "m.npz")]) == 0
    out = capsys.readouterr().out
    model = sk.load_model(ws / "m.npz")
    rho = np.max(np.abs(np.linalg.eigvals(model.A_)))
    for pattern in (r"^realization +linear$", r"^lift +Monomials, degree 1, \d+ features$", r"^delays +1$",
                    r"^Ts +0.05 s \(20 Hz\)$", r"^inputs +3 inputs$", r"^outputs +6 outputs$",
                    rf"^rank +{model.rank_}$", rf"^null-space dimension +{model.null_dim_}$",
                    rf"^spectral radius of A +{rho:.4f}$", r"^validation error +[\d.e-]+ m",
                    r"^training data +[0-9a-f]{64}$"):
        assert re.search(pattern, out, re.M), (pattern, out)
    assert repr(model).startswith("LinearKoopman(n_outputs=6, n_inputs=3, n_delays=1, Ts=0.05 s, lift=Monomials(")


def test_set_overrides_any_key_typed_by_toml_and_seed_sets_the_draws(ws, tmp_path):
    out = tmp_path / "s.sqlite"
    assert main(["collect", str(ws / "c.toml"), "--no-progress", "--output", str(out), "--seed", "7",
                 "--set", "loop.duration=1.5", "--set", "collect.ramp_time=0.5",
                 "--set", "rig.faults={ noise = 0.0 }"]) == 0
    meta = read_sidecar(out)["metadata"]["config"]
    assert meta["loop"]["duration"] == 1.5 and meta["collect"]["ramp_time"] == 0.5 and meta["collect"]["seed"] == 7
    assert read_recording(out)["y"].shape[0] == 30
    u7 = read_recording(out)["u_app"]
    assert main(["collect", str(ws / "c.toml"), "--no-progress", "--output", str(out), "--overwrite",
                 "--set", "loop.duration=1.5", "--set", "collect.ramp_time=0.5", "--seed", "8"]) == 0
    assert not np.array_equal(read_recording(out)["u_app"], u7)                 # another seed, other inputs
    assert main(["run", str(ws / "r.toml"), "--no-progress", "--set", "run.controller=K-BMPC"]) == 64


def test_progress_bars_only_on_a_terminal(ws, tmp_path, capfd):
    assert main(["collect", str(ws / "c.toml"), "--output", str(tmp_path / "p.sqlite"),
                 "--set", "loop.duration=1.0"]) == 0        # no --no-progress, but stderr is not a terminal
    err = capfd.readouterr().err
    assert "\r" not in err and "tick/s" not in err


def test_a_diverged_fit_exits_2_and_saves_only_when_allowed(ws, tmp_path, monkeypatch, caplog):
    import softkoop.hardware.workflow as workflow

    real = workflow.fit_recordings

    def diverging(*a, **k):                    # the real fit, its validation rollout reported diverged
        model, res, summary = real(*a, **k)
        return model, res, {**summary, "diverged": True}

    monkeypatch.setattr(workflow, "fit_recordings", diverging)
    out = tmp_path / "d.npz"
    assert main(["fit", str(ws / "c.sqlite"), "--degree", "1", "-o", str(out)]) == 2
    assert not out.exists() and "diverged; nothing saved" in caplog.text
    assert main(["fit", str(ws / "c.sqlite"), "--degree", "1", "-o", str(out), "--allow-diverged"]) == 0
    assert out.exists()


def test_fit_summary_has_units_and_the_l1_options_reach_the_solver(ws, tmp_path, capsys, caplog):
    from softkoop.koopman.solvers import lasso_gram, lasso_options

    rng = np.random.default_rng(0)
    X = rng.standard_normal((40, 8))
    G, R = X.T @ X, X.T @ (X @ rng.standard_normal((8, 2)))
    with caplog.at_level(logging.WARNING), lasso_options(tol=1e-300, max_iter=1):
        lasso_gram(G, R, 5.0)
    assert "above tol 1e-300 after 1 coordinate-descent sweeps" in caplog.text
    assert main(["fit", str(ws / "c.sqlite"), "--degree", "1", "--lam", "0.5", "--tol", "1e-6", "--max-iter",
                 "1000", "-o", str(tmp_path / "l1.npz")]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^L1 weight \(lam\) +0.5$", out, re.M) and re.search(r"^Ts +0.05 s \(20 Hz\)$", out, re.M)
    assert not re.search(r"\d\.\d{8,}", out), out                             # no 16-digit floats
    with pytest.raises(SystemExit) as exc:
        main(["fit", str(ws / "c.sqlite"), "--tol", "0", "-o", str(tmp_path / "x.npz")])
    assert exc.value.code == 64


def test_help_is_plain_text(capsys):
    for argv in ([], ["collect"], ["run"], ["fit"], ["evaluate"], ["info"], ["recording"]):
        with pytest.raises(SystemExit):
            main([*argv, "--help"])
        text = capsys.readouterr().out
        assert "``" not in text and ":class:" not in text and ":mod:" not in text, argv


def test_evaluate_labels_the_model_by_realization_and_file(ws, capsys):
    assert main(["evaluate", str(ws / "m.npz"), str(ws / "c.sqlite"), "--train", str(ws / "c.sqlite")]) == 0
    table = capsys.readouterr().out
    assert re.search(r"^linear \(m.npz\) ", table, re.M) and re.search(r"^ARX \(1 delay\) ", table, re.M), table


def test_fit_reads_csv_in_ms_with_a_delimiter_and_a_column_mapping(ws, tmp_path, capsys):
    trajs = sk.hardware.to_trajectories(ws / "c.sqlite")
    rows = ["time;p0;p1;p2;a;b;c;d;e;f"]
    for k in range(len(trajs[0])):
        tr = trajs[0]
        rows.append(";".join(f"{v:.9g}" for v in [1e3 * tr.t[k], *tr.u[k], *tr.y[k]]))
    (tmp_path / "ms.csv").write_text("\n".join(rows) + "\n")
    argv = ["fit", str(tmp_path / "ms.csv"), "--degree", "1", "--time-unit", "ms", "--delimiter", ";",
            "--columns", "t=time", "u=p0,p1,p2", "y=a,b,c,d,e,f", "-o", str(tmp_path / "ms.npz")]
    assert main(argv) == 0
    assert re.search(r"^Ts +0.05 s \(20 Hz\)$", capsys.readouterr().out, re.M)
    assert sk.load_model(tmp_path / "ms.npz").Ts_ == pytest.approx(0.05)
    argv[argv.index("ms")] = "s"                                   # t read in s: Ts = 50 s, refused by the loop
    argv[-1] = str(tmp_path / "s.npz")
    assert main(argv) == 0
    assert sk.load_model(tmp_path / "s.npz").Ts_ == pytest.approx(50.0)
