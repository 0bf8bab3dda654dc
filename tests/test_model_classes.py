"""Loading without side effects (issue 20, item 6): every saveable model class, on every kind of lift,
reloads in a fresh process that imports only ``softkoop``; the file names the class's module and
``load_model`` imports it from an allowlist (never pickle)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import softkoop as sk
from softkoop._model import DynamicalModel
from softkoop._modelfile import MODEL_MODULES
from softkoop.data.trajectory import Trajectory
from softkoop.koopman.lifting import Monomials
from softkoop.koopman.reduction import svd_reduce
from softkoop.loads import LoadedBilinearKoopman, LoadedLinearKoopman, LoadedNonlinearKoopman
from softkoop.loads.lifting import LoadLift

ROOT = Path(__file__).resolve().parents[1]


def _trajs(loads=False, n_traj=4, T=60):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n_traj):
        u = rng.uniform(-1, 1, (T, 1))
        w = np.full((T, 1), 0.2 * i) if loads else None
        y = np.zeros((T, 2))
        for k in range(T - 1):
            y[k + 1] = [0.8 * y[k, 0] + 0.3 * u[k, 0] + (0 if w is None else 0.2 * w[k, 0]),
                        0.6 * y[k, 1] + 0.2 * y[k, 0] ** 2 + 0.1 * y[k, 0] * u[k, 0]]
        out.append(Trajectory(0.05 * np.arange(T), y + 1e-3 * rng.standard_normal(y.shape), u, w))
    return out


def _models():
    tr, trw = _trajs(), _trajs(loads=True)
    X = np.vstack([t.y for t in tr])
    reduced = svd_reduce(Monomials(3, 2), X, rank=6)
    return {
        "LinearKoopman/Monomials": sk.LinearKoopman(Monomials(2), n_delays=1).fit(tr),
        "LinearKoopman/ReducedLift": sk.LinearKoopman(reduced).fit(tr),
        "LinearKoopman/ProjectedLift": sk.LinearKoopman(Monomials(2), reduce=0.99).fit(tr),
        "BilinearKoopman/Monomials": sk.BilinearKoopman(Monomials(2)).fit(tr),
        "NonlinearKoopman/ProjectedLift": sk.NonlinearKoopman(Monomials(2), reduce=0.99).fit(tr),
        "ContinuousKoopman/Monomials": sk.ContinuousKoopman(Monomials(2)).fit(tr),
        # a LoadLift (softkoop.loads.lifting) inside a model of softkoop.koopman: y_1 taken as the "load"
        "LinearKoopman/LoadLift": sk.LinearKoopman(LoadLift(Monomials(2), 1)).fit(tr),
        "LoadedLinearKoopman/Monomials": LoadedLinearKoopman(Monomials(2)).fit(trw),
        "LoadedLinearKoopman/ReducedLift": LoadedLinearKoopman(reduced).fit(trw),
        "LoadedBilinearKoopman/Monomials": LoadedBilinearKoopman(Monomials(2)).fit(trw),
        "LoadedNonlinearKoopman/Monomials": LoadedNonlinearKoopman(Monomials(1), n_delays=1).fit(trw),
    }


_CHILD = """
import json, sys
import numpy as np
import softkoop
before = sorted(m for m in sys.modules if m.startswith("softkoop.loads"))
model = softkoop.load_model(sys.argv[1])
with np.load(sys.argv[2]) as f:
    tr = softkoop.Trajectory(f["t"], f["y"], f["u"], f["w"] if "w" in f.files else None)
print(json.dumps({"class": type(model).__name__, "lift": type(model.lift_).__name__, "loads_before": before,
                  "y": model.predict_trajectory(tr).tolist()}))
"""


def test_every_saveable_class_is_covered():
    for mod in MODEL_MODULES:
        __import__(mod)

    def saveable(c):
        return (c.__module__ in MODEL_MODULES and not c.__name__.startswith("_")
                and c._from_file.__func__ is not DynamicalModel._from_file.__func__)

    def subclasses(c):
        return [c] + [s for k in c.__subclasses__() for s in subclasses(k)]

    covered = {k.split("/")[0] for k in _models()}
    assert {c.__name__ for c in subclasses(DynamicalModel) if saveable(c)} == covered


def test_every_model_and_lift_reloads_in_a_fresh_process(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    for name, model in _models().items():
        path = model.save(tmp_path / f"{name.replace('/', '_')}.npz")
        tr = _trajs(loads=name.startswith("Loaded"), n_traj=1, T=20)[0]
        data = tmp_path / "tr.npz"
        np.savez(data, t=tr.t, y=tr.y, u=tr.u, **({"w": tr.w} if tr.w is not None else {}))
        p = subprocess.run([sys.executable, "-c", _CHILD, str(path), str(data)], capture_output=True, text=True,
                           timeout=300, env=env)
        assert p.returncode == 0, f"{name}: {p.stderr.strip().splitlines()[-1:]}"
        got = json.loads(p.stdout)
        assert (got["class"], got["lift"]) == tuple(name.split("/")), name
        assert got["loads_before"] == [], "the child must start without softkoop.loads imported"
        np.testing.assert_allclose(got["y"], model.predict_trajectory(tr), rtol=1e-12, atol=1e-12, err_msg=name)


def test_the_header_names_the_module_and_only_allowlisted_modules_are_imported(tmp_path):
    model = _models()["LinearKoopman/Monomials"]
    path = model.save(tmp_path / "m.npz")
    with np.load(path) as f:
        meta, arrays = json.loads(str(f["meta"])), {k: f[k] for k in f.files if k != "meta"}
    assert meta["module"] == "softkoop.koopman.lifted" and meta["class"] == "LinearKoopman"
    for module, msg in [("os", r"module: expected one of \['softkoop.koopman.lifted'"),
                        ("softkoop.koopman.nonlinear", r"class: expected a saved softkoop model class, received "
                                                       r"'LinearKoopman' \(not a model class of softkoop.koopman.nonlinear\)")]:
        np.savez(tmp_path / "t.npz", meta=np.array(json.dumps({**meta, "module": module})), **arrays)
        with pytest.raises(sk.ModelFileError, match=msg):
            sk.load_model(tmp_path / "t.npz")
    np.savez(tmp_path / "t.npz", meta=np.array(json.dumps({**meta, "class": "_Lifted"})), **arrays)
    with pytest.raises(sk.ModelFileError, match=r"class: expected a saved softkoop model class, received '_Lifted'"):
        sk.load_model(tmp_path / "t.npz")


def test_files_of_version_2_without_module_or_checksum_still_load(tmp_path):
    model = _models()["LoadedLinearKoopman/Monomials"]
    path = model.save(tmp_path / "m.npz")
    with np.load(path) as f:
        meta, arrays = json.loads(str(f["meta"])), {k: f[k] for k in f.files if k != "meta"}
    for k in ("module", "arrays_sha256"):
        meta.pop(k)
    np.savez(tmp_path / "v2.npz", meta=np.array(json.dumps({**meta, "version": 2})), **arrays)
    back = sk.load_model(tmp_path / "v2.npz")
    assert type(back) is LoadedLinearKoopman
    np.testing.assert_array_equal(back.A_w_, model.A_w_)


def test_a_class_outside_the_allowlist_cannot_be_saved(tmp_path):
    class Mine(sk.LinearKoopman):
        pass

    model = Mine(Monomials(1)).fit(_trajs())
    with pytest.raises(TypeError, match=r"Mine: only the model classes of \['softkoop.koopman.lifted'.*can be saved"):
        model.save(tmp_path / "m.npz")


def test_a_lift_naming_a_module_outside_the_allowlist_is_refused(tmp_path):
    path = _models()["LinearKoopman/LoadLift"].save(tmp_path / "m.npz")
    with np.load(path) as f:
        meta, arrays = json.loads(str(f["meta"])), {k: f[k] for k in f.files if k != "meta"}
    assert meta["fitted"]["lift_"]["module"] == "softkoop.loads.lifting"
    meta["fitted"]["lift_"]["module"] = "os"
    np.savez(tmp_path / "t.npz", meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(sk.ModelFileError, match=r"d\['module'\]: expected one of \['softkoop.koopman.lifting'"):
        sk.load_model(tmp_path / "t.npz")
