"""Model files (issue 13, row 14 and section 5): every attack on a saved ``.npz`` is refused by
``load_model`` with one named error, :class:`softkoop.koopman.ModelFileError`, before the model is used.

Each test tampers a real file written by ``save`` and rewrites it with ``np.savez`` (no pickle). The
rewrite recomputes the arrays' checksum (as a determined attacker could), so that each test reaches the
check it is about; test_an_edited_array_fails_the_checksum leaves the old checksum in place."""
import io as _io
import json
import os
import re
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import softkoop as sk
from softkoop import BilinearKoopman, LinearKoopman, Monomials, NonlinearKoopman, Trajectory, load_model
from softkoop._model import arrays_digest
from softkoop.koopman import LiftSizeError, ModelFileError


def _data():
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, (200, 1))
    y = np.zeros((200, 2))
    for k in range(199):
        y[k + 1] = [0.9 * y[k, 0] + 0.2 * u[k, 0], 0.7 * y[k, 1] + 0.3 * y[k, 0] ** 2]
    return Trajectory(0.1 * np.arange(200), y, u)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """Real files of three realizations: ``{name: (model, path)}``."""
    tr = _data()
    d = tmp_path_factory.mktemp("models")
    models = {"linear": LinearKoopman(Monomials(2), n_delays=1).fit(tr),
              "bilinear": BilinearKoopman(Monomials(2)).fit(tr),
              "nonlinear": NonlinearKoopman(Monomials(2), reduce=0.99).fit(tr)}
    return {k: (m, m.save(d / f"{k}.npz")) for k, m in models.items()}


def _read(path):
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    return json.loads(str(arrays.pop("meta"))), arrays


def _write(path, meta, arrays, raw_meta=None, reseal=True):
    if reseal and isinstance(meta, dict) and "arrays_sha256" in meta:
        meta = {**meta, "arrays_sha256": arrays_digest(arrays)}
    np.savez(path, meta=np.array(json.dumps(meta) if raw_meta is None else raw_meta), **arrays)
    return path


def _tampered(saved, tmp_path, name="linear", meta_fn=None, arrays_fn=None, raw_meta=None):
    meta, arrays = _read(saved[name][1])
    if meta_fn:
        meta_fn(meta)
    if arrays_fn:
        arrays_fn(arrays)
    return _write(tmp_path / "t.npz", meta, arrays, raw_meta)


def test_untampered_files_load_and_predict_the_same(saved):
    tr = _data().slice(0, 40)
    for model, path in saved.values():
        back = load_model(path)
        np.testing.assert_array_equal(back.predict_trajectory(tr), model.predict_trajectory(tr))


def test_model_file_error_is_a_value_error_exported_from_koopman():
    assert issubclass(ModelFileError, ValueError) and sk.koopman.ModelFileError is ModelFileError


def test_nan_matrix_is_refused(saved, tmp_path):
    def nan_a(a):
        a["A_"] = a["A_"].copy()
        a["A_"][0, 0] = np.nan
    path = _tampered(saved, tmp_path, arrays_fn=nan_a)
    with pytest.raises(ModelFileError, match="A_: expected finite values, received 1 NaN or infinite entries"):
        load_model(path)


def test_inf_coefficients_of_a_nonlinear_model_are_refused(saved, tmp_path):
    path = _tampered(saved, tmp_path, "nonlinear", arrays_fn=lambda a: a.update(W_=np.full_like(a["W_"], np.inf)))
    with pytest.raises(ModelFileError, match="W_: expected finite values"):
        load_model(path)


@pytest.mark.parametrize("key, bad", [("A_", np.zeros((3, 3))), ("B_", np.zeros((5, 2))), ("P_", np.zeros((2,)))])
def test_wrong_shapes_are_refused_before_any_matmul(saved, tmp_path, key, bad):
    path = _tampered(saved, tmp_path, arrays_fn=lambda a: a.update({key: bad}))
    with pytest.raises(ModelFileError, match=rf"{key}: expected shape \("):
        load_model(path)


def test_bilinear_h_of_the_wrong_shape_is_refused(saved, tmp_path):
    path = _tampered(saved, tmp_path, "bilinear", arrays_fn=lambda a: a.update(H_=a["H_"][:, :-1]))
    with pytest.raises(ModelFileError, match=r"H_: expected shape \(1, \d+, \d+\), received"):
        load_model(path)


def test_missing_array_is_named(saved, tmp_path):
    path = _tampered(saved, tmp_path, arrays_fn=lambda a: a.pop("B_"))
    with pytest.raises(ModelFileError, match="B_: expected this array in the model file"):
        load_model(path)


def test_string_array_is_refused(saved, tmp_path):
    path = _tampered(saved, tmp_path, arrays_fn=lambda a: a.update(A_=np.array(["x"] * 4)))
    with pytest.raises(ModelFileError, match=r"A_: expected a plain numeric or bool array, received dtype <U1"):
        load_model(path)


@pytest.mark.parametrize("value, shown", [(-1, "-1"), (0, "0"), ("abc", "'abc'"), (None, "None"), (True, "True")])
def test_bad_sampling_period_is_refused(saved, tmp_path, value, shown):
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m.update(Ts_=value))
    with pytest.raises(ModelFileError, match=rf"Ts_: expected a finite float > 0.0, received {shown}"):
        load_model(path)


def test_nan_sampling_period_is_refused(saved, tmp_path):
    meta, arrays = _read(saved["linear"][1])
    raw = json.dumps(meta).replace(f'"Ts_": {meta["Ts_"]!r}', '"Ts_": NaN')
    with pytest.raises(ModelFileError, match="Ts_: expected a finite float > 0.0, received nan"):
        load_model(_write(tmp_path / "t.npz", meta, arrays, raw_meta=raw))


@pytest.mark.parametrize("value", [-4, 1.5, "2"])
def test_bad_history_length_is_refused(saved, tmp_path, value):
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m.update(n_delays=value))
    with pytest.raises(ModelFileError, match=r"n_delays: expected a finite int >= 0"):
        load_model(path)


def test_history_length_disagreeing_with_the_model_is_refused(saved, tmp_path):
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m.update(n_delays=3))
    # the header says 3 delays, the lift was built for 1: 2 + 3 * 3 = 11 variables expected, 5 found
    with pytest.raises(ModelFileError, match=r"lift_: expected a lift of 11 variables \(n=2, m=1, n_delays=3\), received 5"):
        load_model(path)


def test_dimensions_disagreeing_with_the_lift_are_refused(saved, tmp_path):
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m.update(n_outputs_=3))
    with pytest.raises(ModelFileError, match=r"lift_: expected a lift of \d+ variables \(n=3"):
        load_model(path)


@pytest.mark.parametrize("key", ["class", "config", "fitted"])
def test_missing_header_key_is_named(saved, tmp_path, key):
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m.pop(key))
    with pytest.raises(ModelFileError, match=rf"meta: expected the key '{key}'"):
        load_model(path)


def test_missing_fitted_key_is_named(saved, tmp_path):
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m["fitted"].pop("lift_"))
    with pytest.raises(ModelFileError, match="LinearKoopman: inconsistent model file \\(KeyError: 'lift_'\\)"):
        load_model(path)


def test_unknown_class_and_unknown_config_are_refused(saved, tmp_path):
    with pytest.raises(ModelFileError, match="class: expected a saved softkoop model class, received 'Pickle'"):
        load_model(_tampered(saved, tmp_path, meta_fn=lambda m: m.update({"class": "Pickle"})))
    with pytest.raises(ModelFileError, match="inconsistent model file \\(TypeError: .*frobnicate"):
        load_model(_tampered(saved, tmp_path, meta_fn=lambda m: m["config"].update(frobnicate=1)))


def test_bad_json_is_one_named_error(saved, tmp_path):
    path = _tampered(saved, tmp_path, raw_meta='{"class": "LinearKoopman", ')
    with pytest.raises(ModelFileError, match="meta: expected valid JSON, received an error at character"):
        load_model(path)
    path = _tampered(saved, tmp_path, raw_meta="[1, 2]")
    with pytest.raises(ModelFileError, match="meta: expected a JSON object, received list"):
        load_model(path)


def test_foreign_or_old_headers_are_refused(tmp_path):
    path = tmp_path / "foreign.npz"
    np.savez(path, meta=np.array(json.dumps({"class": "Pickle"})))
    with pytest.raises(ModelFileError, match=r"meta: expected format 'softkoop-model' version 3 \(or 2\), received format None"):
        load_model(path)
    np.savez(path, x=np.zeros(3))
    with pytest.raises(ModelFileError, match="meta: expected a JSON header string in the model file"):
        load_model(path)


def test_not_an_npz_file_is_refused(tmp_path):
    path = tmp_path / "garbage.npz"
    path.write_bytes(b"\x00\x01 not a zip archive")
    with pytest.raises(ModelFileError, match="path: expected a readable softkoop model .npz"):
        load_model(path)
    with pytest.raises(ModelFileError, match="path: expected a readable softkoop model .npz"):
        load_model(tmp_path / "missing.npz")


def test_pickled_object_arrays_are_never_unpickled(saved, tmp_path):
    meta, arrays = _read(saved["linear"][1])
    arrays["A_"] = np.array([{"evil": 1}], dtype=object)          # needs pickle to read back
    np.savez(tmp_path / "t.npz", meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ModelFileError, match=r"A_: expected a plain numeric or bool array, received dtype object "
                                             r"\(nothing is unpickled\)"):
        load_model(tmp_path / "t.npz")


def test_huge_lift_is_refused_before_it_is_built(saved, tmp_path):
    # degree 12 in 40 variables: 206,379,406,870 monomials (once 23 GB before the OOM kill)
    huge = {"type": "Monomials", "degree": 12, "n_vars": 40, "names": None, "constant": True,
            "center": None, "scale": None}
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m["fitted"].update(lift_=huge))
    with pytest.raises(ModelFileError, match=r"lift: expected at most MAX_FEATURES=200,000 features, received "
                                             r"Monomials\(degree=12, n_vars=40\) with 206,379,406,870 features") as err:
        load_model(path)
    assert isinstance(err.value.__cause__, LiftSizeError)


def test_tampered_lift_values_are_refused(saved, tmp_path):
    def nan_center(m):
        m["fitted"]["lift_"]["center"][0] = float("nan")
    meta, arrays = _read(saved["linear"][1])
    nan_center(meta)
    raw = json.dumps(meta)                                         # NaN is written as a bare NaN token
    with pytest.raises(ModelFileError, match="center: expected finite values"):
        load_model(_write(tmp_path / "t.npz", meta, arrays, raw_meta=raw))
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m["fitted"]["lift_"].update(scale=[1.0, -1.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ModelFileError, match="scale: expected positive entries"):
        load_model(path)


def test_tampered_pca_projection_is_refused(saved, tmp_path):
    def bad_p(m):
        m["fitted"]["lift_"]["P"] = m["fitted"]["lift_"]["P"][:-1]
    with pytest.raises(ModelFileError, match="base: expected a lift of the|center: expected shape"):
        load_model(_tampered(saved, tmp_path, "nonlinear", meta_fn=bad_p))
    with pytest.raises(ModelFileError, match="lift_: expected a PCA projection with reduce=0.99, received lift type Monomials"):
        load_model(_tampered(saved, tmp_path, "nonlinear",
                             meta_fn=lambda m: m["fitted"].update(lift_=m["fitted"]["lift_"]["base"])))


def test_bad_training_range_is_refused(saved, tmp_path):
    path = _tampered(saved, tmp_path, arrays_fn=lambda a: a.update(y_range_=np.zeros((2, 5))))
    with pytest.raises(ModelFileError, match=r"y_range_: expected shape \(2, 2\), received \(2, 5\)"):
        load_model(path)


def test_negative_fitted_counts_are_refused(saved, tmp_path):
    path = _tampered(saved, tmp_path, meta_fn=lambda m: m["fitted"].update(n_dropped_=-3))
    with pytest.raises(ModelFileError, match="n_dropped_: expected an integer >= 0, received -3"):
        load_model(path)


# -- bounded before read (issue 21, item 7) -------------------------------------------------------
# Each attack is a file a user could be handed; load_model must refuse it with ModelFileError before
# it allocates the memory the file asks for, and never hang. The builders write zip members by hand
# (streamed, deflated) so that a file of a few MB can declare GiB.
def _npy_header(dtype, shape):
    buf = _io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                                               "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue()


def _member(zf, name, a=None, *, dtype=float, shape=None, zeros=False, symlink=False):
    """``name.npy``: the array ``a``; or a header of ``shape`` followed by nothing, or by its zeros:
    ``zeros=True`` streams them (a real, slow-to-build file of a few MB deflated), ``zeros="claimed"``
    writes none but declares their size in the zip directory (what a reader sees before it reads)."""
    info = zipfile.ZipInfo(name + ".npy", date_time=(2020, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    if symlink:
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
    head = b"" if a is not None else _npy_header(dtype, shape)
    n = int(np.prod(shape)) * np.dtype(dtype).itemsize if zeros else 0
    with zf.open(info, "w", force_zip64=True) as out:
        if a is not None:
            a = np.asarray(a)
            out.write(_npy_header(a.dtype, a.shape) + a.tobytes())
            return
        out.write(head)
        block, left = bytes(1 << 24), n if zeros is True else 0
        while left > 0:
            out.write(block[:min(left, len(block))])
            left -= len(block)
    if zeros == "claimed":
        zf.getinfo(info.filename).file_size = len(head) + n


def _zip(path, meta, arrays, *extra):
    with zipfile.ZipFile(path, "w", allowZip64=True, compresslevel=1) as zf:
        _member(zf, "meta", np.array(json.dumps(meta)))
        for k, a in arrays.items():
            _member(zf, k, a)
        for e in extra:
            e(zf)
    return path


def attack_extra_member(src, path, zeros="claimed"):
    """A valid model plus one member ``junk`` of 2 GiB zeros (2 MB deflated)."""
    meta, arrays = _read(src)
    return _zip(path, meta, arrays, lambda zf: _member(zf, "junk", shape=(1 << 28,), zeros=zeros))


def attack_huge_consistent(src, path, n=198, zeros="claimed"):
    """A consistent linear model on a degree-2 lift of n = 198 outputs: 19,900 features, A_ 19,900^2
    (2.95 GiB of zeros, 13 MB deflated)."""
    meta, _ = _read(src)
    N = 19_900
    meta.update(n_outputs_=n)
    meta["fitted"]["lift_"].update(n_vars=n, names=None, center=[0.0] * n, scale=[1.0] * n)
    small = {"y_range_": np.vstack([-np.ones(n), np.ones(n)]), "u_range_": np.array([[-1.0], [1.0]]),
             "B_": np.zeros((N, 1))}
    return _zip(path, meta, small, lambda zf: _member(zf, "A_", shape=(N, N), zeros=zeros))


def attack_huge_header(src, path):
    """``A_``'s .npy header declares (200,000, 200,000) floats (298 GiB); no data follows."""
    meta, arrays = _read(src)
    arrays.pop("A_")
    return _zip(path, meta, arrays, lambda zf: _member(zf, "A_", shape=(200_000, 200_000)))


def attack_symlink_member(src, path):
    """``A_.npy`` stored as a symbolic link (its content is a link target)."""
    meta, arrays = _read(src)
    a = arrays.pop("A_")
    return _zip(path, meta, arrays, lambda zf: _member(zf, "A_", a, symlink=True))


def attack_range(src, path, key, value, reseal=True):
    """``key`` replaced by ``value``; ``reseal``: the checksum recomputed too."""
    meta, arrays = _read(src)
    arrays[key] = value
    return _write(path, meta, arrays, reseal=reseal)


def _load_capped(path, cap_bytes=1 << 30):
    """load_model in a child under a 1 GiB address-space limit: (exit code, last stderr line, MB by which
    the peak RSS grew beyond what ``import softkoop`` took)."""
    code = ("import resource, sys\n"
            f"resource.setrlimit(resource.RLIMIT_AS, ({cap_bytes + (600 << 20)}, {cap_bytes + (600 << 20)}))\n"
            "import softkoop\n"
            "print('base_mb', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024, file=sys.stderr)\n"
            "try:\n    softkoop.load_model(sys.argv[1])\n"
            "except softkoop.ModelFileError as e:\n    print('ModelFileError:', e, file=sys.stderr); sys.exit(3)\n"
            "finally:\n    print('peak_mb', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024, file=sys.stderr)\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=300, env=env)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    base = next((int(ln.split()[1]) for ln in lines if ln.startswith("base_mb")), 0)
    peak = next((int(ln.split()[1]) for ln in lines if ln.startswith("peak_mb")), None)
    err = next((ln for ln in reversed(lines) if not ln.startswith(("peak_mb", "base_mb"))), "")
    return p.returncode, err, None if peak is None else peak - base


@pytest.mark.parametrize("attack, msg", [
    (attack_extra_member, r"junk: expected only the members of a LinearKoopman file \(.*\), received an extra member"),
    (attack_huge_consistent, r"arrays: expected at most max_bytes=1,073,741,824 bytes of arrays in a model file, "
                             r"received 3,168,\d{3},\d{3} \(the largest, A_, has shape \(19900, 19900\) float64\)"),
    (attack_huge_header, r"A_: expected .*received .*shape \(200000, 200000\)"),
])
def test_oversized_files_are_refused_before_the_memory_is_allocated(saved, tmp_path, attack, msg):
    path = attack(saved["linear"][1], tmp_path / "attack.npz")
    assert path.stat().st_size < 20e6                    # a few MB on disk
    code, err, peak = _load_capped(path)
    assert code == 3, err                                # ModelFileError, not MemoryError or a kill
    assert re.search(msg, err), err
    assert peak < 300, f"peak RSS grew {peak} MB"        # the GiB the file asks for are never allocated


def test_a_symlinked_member_is_refused(saved, tmp_path):
    with pytest.raises(ModelFileError, match=r"A_.npy: expected regular zip members, received a symbolic link"):
        load_model(attack_symlink_member(saved["linear"][1], tmp_path / "s.npz"))


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "model.npz"
    os.mkfifo(fifo)
    code = "import sys, softkoop\ntry:\n    softkoop.load_model(sys.argv[1])\nexcept softkoop.ModelFileError as e:\n    print(e)\n"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    p = subprocess.run([sys.executable, "-c", code, str(fifo)], capture_output=True, text=True, timeout=60, env=env)
    assert "path: expected a regular file" in p.stdout, p.stdout + p.stderr


def test_a_folder_is_refused(tmp_path):
    with pytest.raises(ModelFileError, match="path: expected a regular file"):
        load_model(tmp_path)


def test_an_edited_array_fails_the_checksum(saved, tmp_path):
    path = attack_range(saved["linear"][1], tmp_path / "e.npz", "u_range_", np.array([[-1e300], [1e300]]),
                        reseal=False)
    with pytest.raises(ModelFileError, match=r"arrays_sha256: expected the checksum saved in the header, "
                                             r"received arrays with another checksum \(edited or corrupted\)"):
        load_model(path)


@pytest.mark.parametrize("key, value, msg", [
    ("u_range_", np.array([[-1e300], [1e300]]), r"u_range_: expected finite values of magnitude at most 1e\+12"),
    ("y_range_", np.array([[1.0, 1.0], [0.0, 0.0]]), r"y_range_: expected min <= max in every column, received "
                                                     r"min 1 > max 0 in column 0"),
])
def test_ranges_are_validated_even_with_a_recomputed_checksum(saved, tmp_path, key, value, msg):
    with pytest.raises(ModelFileError, match=msg):
        load_model(attack_range(saved["linear"][1], tmp_path / "r.npz", key, value))


def test_an_unparsable_npy_header_is_a_model_file_error(saved, tmp_path):
    """numpy's header parser raises tokenize.TokenError (not a ValueError) on an unclosed bracket."""
    meta, arrays = _read(saved["linear"][1])
    text = b"{'descr': '<f8', 'fortran_order': False, 'shape': (6, 6"
    raw = b"\x93NUMPY\x01\x00" + len(text.ljust(117) + b"\n").to_bytes(2, "little") + text.ljust(117) + b"\n"

    def broken(zf):
        zf.writestr("A_.npy", raw + bytes(8 * 36))
    arrays.pop("A_")
    with pytest.raises(ModelFileError, match=r"path: expected a readable softkoop model .npz.*TokenError"):
        load_model(_zip(tmp_path / "h.npz", meta, arrays, broken))


def test_only_model_file_errors_escape(saved, tmp_path):
    """A fuzz of truncations and byte flips of a real file, anywhere and inside the .npy headers
    (whose parser raised tokenize.TokenError): every failure is a ModelFileError."""
    data = saved["bilinear"][1].read_bytes()
    heads = [m.start() for m in re.finditer(rb"\x93NUMPY", data)]
    rng = np.random.default_rng(0)
    path = tmp_path / "f.npz"
    for i in range(900):
        b = bytearray(data[:int(rng.integers(0, len(data)))] if i % 3 == 0 else data)
        where = (rng.integers(0, len(b), size=int(rng.integers(1, 6))) if i % 2 else
                 [int(rng.choice(heads)) + int(rng.integers(10, 118))])
        for k in where:
            if k < len(b):
                b[k] = int(rng.integers(0, 256))
        path.write_bytes(bytes(b))
        try:
            load_model(path)
        except ModelFileError:
            pass


def test_only_model_file_errors_escape_from_edited_headers(saved, tmp_path):
    """Random edits of the JSON header (values replaced by numbers, strings, lists, NaN, huge
    integers, keys deleted) of the three realizations: every failure is a ModelFileError."""
    import copy
    import random

    rnd = random.Random(0)
    values = [None, -1, 0, 2.5, 1e300, float("nan"), "x", [], {}, [1, 2], True, 10 ** 30, {"type": "Monomials"}]

    def edit(obj):
        keys = list(obj) if isinstance(obj, dict) else range(len(obj))
        k = rnd.choice(list(keys))
        if isinstance(obj[k], (dict, list)) and obj[k] and rnd.random() < 0.5:
            edit(obj[k])
        elif isinstance(obj, dict) and rnd.random() < 0.15:
            del obj[k]
        else:
            obj[k] = copy.deepcopy(rnd.choice(values))

    for name in ("linear", "bilinear", "nonlinear"):
        meta0, arrays = _read(saved[name][1])
        for _ in range(100):
            meta = copy.deepcopy(meta0)
            for _ in range(rnd.randint(1, 3)):
                edit(meta)
            try:
                load_model(_write(tmp_path / "h.npz", meta, arrays))
            except ModelFileError:
                pass
