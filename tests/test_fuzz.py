"""Fuzzing of the Python API, the model files and the CSV command line (issue 7, item 4).

Contract under test: whatever a caller passes, only ``ctkrs.CtkrsError``
subclasses escape (``InputError`` is also a ``ValueError``) - never a bare
ValueError/TypeError/OverflowError, a PanicException or a SystemError - and a
value that is returned contains no NaN. The command line exits with 0 or 2 and
never prints a traceback.

Bounded time: example counts are small (CTKRS_FUZZ_EXAMPLES raises them for a
longer local run). Inputs that trigger bugs already known are excluded from
the random strategies and pinned by the xfail tests at the end of the file,
so a random run stays green until a *new* bug appears.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import ctkrs

# See tests/test_properties.py: import hypothesis' failure reporter quietly (DeprecationWarning under -W error).
with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)
    try:
        import hypothesis.extra._patching  # noqa: F401
    except Exception:  # pragma: no cover
        pass

EXAMPLES = int(os.environ.get("CTKRS_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
ROOT = Path(__file__).resolve().parents[1]


def call(f, *args, **kw):
    """Run f; return its value, or None when it raised a CtkrsError. Anything else propagates (a failure)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        warnings.simplefilter("ignore", ctkrs.ConvergenceWarning)
        warnings.simplefilter("ignore", ctkrs.InputWarning)  # an input long before the record: a fair warning
        try:
            return f(*args, **kw)
        except ctkrs.CtkrsError as e:
            assert str(e), "a ctkrs error must carry a message"
            assert "panicked" not in str(e)
            return None


def no_nan(x):
    a = np.asarray(x)
    if a.dtype.kind in "fc":
        assert not np.any(np.isnan(a)), x
    return x


# ------------------------------------------------------------------ strategies

any_float = st.floats(allow_nan=True, allow_infinity=True)
finite = st.floats(-1e300, 1e300)
# Python ints are kept within float range: 10**400 is a known OverflowError (see the xfail below).
small_int = st.integers(-(10**300), 10**300)

arrays = st.one_of(
    hnp.arrays(np.float64, st.integers(0, 12), elements=any_float),
    hnp.arrays(np.float64, st.integers(3, 12), elements=finite),
    hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=4), elements=any_float),
    hnp.arrays(st.sampled_from([np.int8, np.int64, np.uint64, np.bool_, np.float32, np.float16]), st.integers(0, 12)),
    hnp.arrays(object, st.integers(0, 6), elements=st.one_of(any_float, st.none(), st.text(max_size=2), small_int)),
    st.lists(st.one_of(any_float, small_int, st.none(), st.text(max_size=3), st.booleans()), max_size=12),
    st.lists(st.lists(finite, max_size=3), max_size=4),
    st.none(), st.text(max_size=5), st.binary(max_size=8), any_float, small_int,
    st.dictionaries(st.text(max_size=2), finite, max_size=3),
)


def good_record(n):
    return st.tuples(
        hnp.arrays(np.float64, n, elements=st.floats(-2.0, 10.0)),
        hnp.arrays(np.float64, n, elements=st.one_of(st.floats(-1e6, 1e6), st.just(0.0), st.just(1.0))),
    )


records = st.one_of(st.tuples(arrays, arrays), st.integers(3, 12).flatmap(good_record))


@st.composite
def inputs(draw):
    """Mostly real inputs built from random numbers (their constructors may refuse: allowed), some garbage."""
    kind = draw(st.sampled_from(["step", "impulse", "pwc", "garbage"]))
    try:
        if kind == "step":
            return ctkrs.Step(draw(st.one_of(any_float, st.floats(-2, 5))), draw(st.one_of(any_float, st.floats(-3, 3))))
        if kind == "impulse":
            return ctkrs.Impulse(draw(st.one_of(any_float, st.floats(-2, 5))), draw(st.one_of(any_float, st.floats(-3, 3))))
        if kind == "pwc":
            m = draw(st.integers(0, 4))
            return ctkrs.PiecewiseConstant(
                draw(st.lists(st.one_of(st.floats(-2, 8), any_float), min_size=m, max_size=m)),
                draw(st.lists(st.one_of(st.floats(-3, 3), any_float), min_size=draw(st.sampled_from([m, m + 1])),
                              max_size=m + 1)),
                draw(st.one_of(st.floats(-3, 3), any_float)),
            )
    except ctkrs.CtkrsError:
        return ctkrs.Step()
    return draw(st.one_of(st.none(), st.integers(), st.text(max_size=3), st.tuples(st.just("step"), st.just([0.0]))))


orders = st.one_of(
    st.sampled_from([(1,), (2,), (1, 2, 3)]),
    st.lists(st.integers(-3, 12), max_size=3),
    st.sampled_from([0, 2, 2.5, (1.5,), ("a",), None, "12", (True,), [[1]], ()]),
)
methods = st.one_of(st.sampled_from(["auto", "dense", "structured"]), st.text(max_size=6), st.none(), st.integers())
baselines = st.one_of(st.sampled_from(["auto", None]), any_float, st.text(max_size=4), st.lists(finite, max_size=2))
bounds = st.one_of(st.none(), st.tuples(any_float, any_float), st.tuples(st.floats(1e-3, 1.0), st.floats(1.5, 50.0)))


def check_model(m, u):
    """A returned model is finite everywhere and answers every query without NaN."""
    for name in ("lam", "beta", "tau", "neg_log_likelihood", "baseline"):
        assert math.isfinite(getattr(m, name)), (name, getattr(m, name))
    span = float(np.max(np.abs(m.t - min(getattr(u, "times", None) or (u.time,)))))
    # Known bugs, pinned below and in test_extremes.py: beta < ~1e-160 (reachable with a user beta_bounds)
    # gives dc_gain = NaN, and lags beyond ~1e150 give dc_gain = -inf. Outside them G(0) must be finite.
    known = m.beta < 1e-150 or not (1e-100 < span < 1e100)
    if not known:
        assert math.isfinite(m.dc_gain), m.dc_gain
    assert np.all(np.isfinite(m.c)) and np.all(np.isfinite(m.t)) and np.all(np.isfinite(m.y))
    grid = np.concatenate([np.linspace(-5, 20, 9), m.t[:3], [1e300, -1e300, 0.0]])
    no_nan(call(m.predict, grid))
    no_nan(call(m.impulse_response, grid))
    no_nan(call(m.step_response, grid))
    # NaN once |omega| * (t_j - input time) overflows is a known bug (xfail below): stay under it.
    w = np.array([0.0, 1e-300, 1e-3, 1.0, 1e3, 1e300, -1.0])
    lag = float(np.max(np.abs(m.t - min(getattr(u, "times", None) or (u.time,)))))
    if not known:
        no_nan(call(m.frequency_response, w[np.abs(w) < 1e306 / max(lag, 1.0)]))
    json.dumps(m.to_dict(), allow_nan=False)
    assert ctkrs.KernelModel.from_dict(json.loads(json.dumps(m.to_dict()))).to_dict() == m.to_dict()


# ------------------------------------------------------------------ the API


@FUZZ
@given(rec=records, u=inputs(), orders=orders, method=methods, baseline=baselines,
       beta_bounds=bounds, r_bounds=bounds)
def test_identify_fuzz(rec, u, orders, method, baseline, beta_bounds, r_bounds):
    t, y = rec
    m = call(ctkrs.identify, t, y, u, orders=orders, method=method, baseline=baseline,
             beta_bounds=beta_bounds, r_bounds=r_bounds)
    if m is not None:
        check_model(m, u)


@FUZZ
@given(rec=records, u=inputs(), order=st.one_of(st.integers(-2, 10), st.sampled_from([1.5, "1", None])),
       lam=any_float, beta=any_float, tau=any_float, method=methods)
def test_neg_log_likelihood_fuzz(rec, u, order, lam, beta, tau, method):
    t, y = rec
    v = call(ctkrs.neg_log_likelihood, t, y, u, order=order, lam=lam, beta=beta, tau=tau, method=method)
    if v is not None:
        assert isinstance(v, float) and math.isfinite(v), v


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 5, 40))
    return ctkrs.identify(t, 1 - np.exp(-t) + 0.01 * rng.standard_normal(40), ctkrs.Step(0, 1), orders=(2,))


# |omega| >= ~2e307 gives NaN today (xfail below): keep the random frequencies under it.
freq_arrays = st.one_of(
    hnp.arrays(np.float64, st.integers(0, 8), elements=st.one_of(st.floats(-1e306, 1e306), st.just(np.nan))),
    arrays,
)


def moderate(u):
    """Inputs whose amplitudes stay below 1e250 (larger ones overflow predict: known bug, xfail below)."""
    w = [getattr(u, "amplitude", None), getattr(u, "area", None), *getattr(u, "values", ()), getattr(u, "initial", None)]
    return all(x is None or abs(x) < 1e250 for x in w)


@FUZZ
@given(at=arrays, u=st.one_of(st.none(), inputs().filter(moderate)), omega=freq_arrays, norm=st.one_of(st.sampled_from(["l2", "l1"]), st.text(max_size=3)))
def test_model_queries_fuzz(model, at, u, omega, norm):
    try:  # |omega| above ~1e307 gives NaN (known bug, xfail below), whatever container carries it
        if np.any(np.abs(np.asarray(omega, dtype=float)) > 1e306):
            omega = []
    except (TypeError, ValueError, OverflowError):
        pass
    no_nan(call(model.predict, at, u))
    no_nan(call(model.impulse_response, at))
    no_nan(call(model.step_response, at))
    no_nan(call(model.frequency_response, omega))
    no_nan(call(model.coefficients, norm))


# ------------------------------------------------------------------ model dicts and files

json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(10**20), 10**20), st.floats(), st.text(max_size=6)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12,
)
FIELDS = ["format", "version", "order", "lam", "beta", "tau", "neg_log_likelihood", "baseline", "input", "method",
          "beta_bounds", "r_bounds", "converged", "at_bound", "per_order", "t", "y", "c"]
# Known bugs (xfail below): a non-mapping "input" (AttributeError) and an out-of-range "order" (OverflowError
# on first use); the random values keep "input" a mapping and "order" a small integer.
safe_values = {
    "input": st.one_of(
        st.dictionaries(st.sampled_from(["type", "time", "amplitude", "area", "times", "values", "initial"]),
                        json_values, max_size=4),
        st.fixed_dictionaries({"type": st.sampled_from(["step", "impulse", "piecewise_constant", "x"]),
                               "time": json_values, "amplitude": json_values, "area": json_values,
                               "times": json_values, "values": json_values})),
    "order": st.one_of(st.integers(1, 8), st.sampled_from([1.5, "2", None, [1]])),
    # a negative tau loads and then breaks summary() (known bug, xfail below)
    "tau": json_values.filter(lambda v: not (isinstance(v, (int, float)) and v < 0)),
}


@st.composite
def model_dicts(draw, base):
    d = dict(base)
    for k in draw(st.lists(st.sampled_from(FIELDS), max_size=4, unique=True)):
        if draw(st.booleans()) and k not in safe_values:
            del d[k]
        else:
            d[k] = draw(safe_values.get(k, json_values))
    return d


@pytest.fixture(scope="module")
def base_dict(model):
    return model.to_dict()


@FUZZ
@given(data=st.data())
def test_from_dict_fuzz(base_dict, data):
    d = data.draw(st.one_of(model_dicts(base_dict), json_values))
    m = call(ctkrs.KernelModel.from_dict, d)
    if m is not None:
        # A model that loads must answer (or refuse with a ctkrs error) without NaN.
        no_nan(call(lambda: m.dc_gain))
        no_nan(call(m.predict, [0.5, 1.0, 3.0]))
        no_nan(call(m.frequency_response, [0.0, 1.0, 10.0]))
        no_nan(call(m.impulse_response, [0.5, 1.0]))
        call(m.summary)


@settings(max_examples=max(10, EXAMPLES // 2), deadline=None, database=None)
@given(data=st.data())
def test_load_fuzz(tmp_path_factory, base_dict, data):
    text = json.dumps(base_dict)
    kind = data.draw(st.sampled_from(["bytes", "truncate", "flip", "json"]))
    if kind == "bytes":
        raw = data.draw(st.binary(max_size=64))
    elif kind == "truncate":
        raw = text.encode()[: data.draw(st.integers(0, len(text) - 1))]
    elif kind == "flip":
        b = bytearray(text.encode())
        for _ in range(data.draw(st.integers(1, 5))):
            b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
        raw = bytes(b)
    else:
        raw = json.dumps(data.draw(model_dicts(base_dict))).encode()
    path = tmp_path_factory.mktemp("load") / "m.json"
    path.write_bytes(raw)
    m = call(ctkrs.load, path)
    if m is not None:
        no_nan(call(m.predict, [0.5, 1.0]))


# ------------------------------------------------------------------ the CSV command line


def run_cli(path, *extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "python") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "ctkrs", "identify", str(path), "--time", "t", "--output", "y",
         "--step-time", "0", "--amplitude", "1", *extra],
        capture_output=True, text=True, env=env, timeout=120,
    )


def assert_clean_exit(p, *, garbage):
    assert "Traceback" not in p.stderr, p.stderr
    assert p.returncode in ((2,) if garbage else (0, 2)), (p.returncode, p.stderr)
    if p.returncode == 2:
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("ctkrs: error: "), p.stderr
    else:
        assert "KernelModel" in p.stdout


GARBAGE = {
    "empty": b"",
    "header_only": b"t,y\n",
    "binary": b"\x00\x01\xff\xfe\x80garbage",
    "short_row": b"t,y\n1,2\n3\n",
    "nan": b"t,y\n1,nan\n2,3\n3,4\n4,5\n",
    "inf": b"t,y\n1,1e309\n2,2\n3,3\n",
    "text_cell": b"t,y\n1,2\n2,abc\n3,4\n",
    "constant": b"t,y\n1,1\n2,1\n3,1\n4,1\n",
    "before_input": b"t,y\n-3,0\n-2,0\n-1,0\n",
    "missing_column": b"time,y\n1,2\n2,3\n3,4\n",
    "nul": b"t,y\x00\n1,2\n",
    "huge_field": b"t,y\n1," + b"9" * 200000 + b"\n",
    "two_rows": b"t,y\n1,1\n2,2\n",
    "quotes": b't,y\n"1,2\n3,4\n',
    "latin1": "t,y\n1,\xe9\n".encode("latin-1"),
}


@pytest.mark.parametrize("name", sorted(GARBAGE))
def test_cli_garbage_files_exit_2(tmp_path, name):
    path = tmp_path / f"{name}.csv"
    path.write_bytes(GARBAGE[name])
    assert_clean_exit(run_cli(path), garbage=True)


def test_cli_missing_file_and_directory_exit_2(tmp_path):
    assert_clean_exit(run_cli(tmp_path / "nope.csv"), garbage=True)
    assert_clean_exit(run_cli(tmp_path), garbage=True)


cells = st.one_of(st.floats(allow_nan=True).map(repr), st.integers(-5, 50).map(str), st.text(max_size=4),
                  st.sampled_from(["", " ", "nan", "inf", "-inf", "1e309", "0x10", "1_0", '"']))


@st.composite
def csv_files(draw):
    if draw(st.booleans()):
        return draw(st.binary(max_size=200))
    cols = draw(st.permutations(draw(st.sampled_from([["t", "y"], ["t", "y", "u"], ["t"], ["y", "t", "t"]]))))
    rows = draw(st.lists(st.lists(cells, min_size=0, max_size=len(cols) + 1), max_size=8))
    sep = draw(st.sampled_from([",", ";", ",,"]))
    text = sep.join(cols) + "\n" + "\n".join(sep.join(r) for r in rows)
    return text.encode("utf-8", "surrogatepass")


@settings(max_examples=max(4, EXAMPLES // 8), deadline=None, database=None)
@given(raw=csv_files())
def test_cli_random_files(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("cli") / "f.csv"
    path.write_bytes(raw)
    assert_clean_exit(run_cli(path), garbage=False)


def test_cli_valid_file_exits_0(tmp_path):
    t = np.linspace(0.0, 5.0, 60)
    y = 1 - np.exp(-t) + 0.01 * np.sin(40 * t)
    path = tmp_path / "ok.csv"
    path.write_text("t,y\n" + "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in zip(t, y)) + "\n")
    p = run_cli(path, "--json", str(tmp_path / "m.json"))
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert ctkrs.load(tmp_path / "m.json").n_samples == 59  # the sample at the step time carries no information


# ------------------------------------------------------------------ known bugs, pinned


def test_complex_samples_are_an_input_error():
    t = np.linspace(0.1, 5, 20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        with pytest.raises(ctkrs.InputError):
            ctkrs.identify(t, (1 - np.exp(-t)) + 0.5j, ctkrs.Step(0, 1))


def test_masked_samples_are_not_used_silently():
    t = np.linspace(0.1, 5, 20)
    y = np.ma.masked_array(1 - np.exp(-t), mask=np.arange(20) == 7)
    y.data[7] = 1e6  # a masked outlier
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        try:
            m = ctkrs.identify(t, y, ctkrs.Step(0, 1))
        except ctkrs.InputError:
            return
    assert m.n_samples == 19


def test_huge_python_int_is_an_input_error():
    with pytest.raises(ctkrs.InputError):
        ctkrs.identify([10**400, 1, 2, 3], [0.1, 0.5, 0.7, 0.8], ctkrs.Step(0, 1))


def test_huge_order_is_an_input_error():
    t = np.linspace(0.1, 5, 20)
    with pytest.raises(ctkrs.InputError):
        ctkrs.identify(t, 1 - np.exp(-t), ctkrs.Step(0, 1), orders=(10**20,))


def test_malformed_bounds_are_input_errors():
    t = np.linspace(0.1, 5, 20)
    for b in (5, (1.0, 2.0, 3.0), "ab"):
        with pytest.raises(ctkrs.InputError):
            ctkrs.identify(t, 1 - np.exp(-t), ctkrs.Step(0, 1), beta_bounds=b)


def test_frequency_response_at_huge_omega_is_finite(model):
    g = model.frequency_response([1e300, 1e307, 2.1e307, 1e308, -1e308, np.finfo(float).max])
    assert not np.any(np.isnan(g)), g
    np.testing.assert_allclose(np.abs(g), 0.0, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        far = ctkrs.identify([1e8, 1e8, 1e8], [0.0, 1.0, 1.0], ctkrs.Step(0.0, 1.0), orders=(1,), baseline=None)
    assert not np.any(np.isnan(far.frequency_response([1e300]))), far.frequency_response([1e300])


@pytest.mark.xfail(strict=True, reason="BUG: dc_gain and frequency_response(0) raise NumericalError (they were NaN) when beta < ~1e-160 (found "
                   "by the fuzzer: t = [2, 2, 2], y = [0, 1, 1], Step(0, 1), beta_bounds=(1.6e-176, 1.0) puts beta on "
                   "the lower bound). G(0) ~ 1/(4 beta) is still representable (2.5e149 at beta = 1e-150); an "
                   "intermediate 1/beta^2 overflows")
@pytest.mark.parametrize("lo", [1e-170, 1e-200])
def test_dc_gain_with_tiny_beta_is_not_nan(lo):
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 5.0, 40))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ctkrs.BoundWarning)
        m = ctkrs.identify(t, 1 - np.exp(-t), ctkrs.Step(0, 1), beta_bounds=(lo, 1.0001 * lo), orders=(1,))
    assert not math.isnan(m.dc_gain)
    assert not np.isnan(m.frequency_response([0.0])[0])


def test_predict_with_huge_amplitude_is_not_nan(model):
    for A in (3.5e306, 1e308):
        for u in (ctkrs.Step(0.0, A), ctkrs.Impulse(0.0, A), ctkrs.PiecewiseConstant([0.0, 1.0], [A, A / 2])):
            y = model.predict([31.0, 1.0], u)
            assert not np.any(np.isnan(y)) and not np.any(np.isneginf(y)), (u, y)


@pytest.mark.parametrize("value", [5, [1], "step", None])
def test_from_dict_non_mapping_input(base_dict, value):
    with pytest.raises(ctkrs.ModelFileError):
        ctkrs.KernelModel.from_dict({**base_dict, "input": value})


@pytest.mark.parametrize("key,value", [("order", -1), ("order", 10**30), ("order", 9), ("lam", 10**400),
                                       ("t", "huge"), ("tau", -1.0), ("lam", -2.0), ("beta", 0.0)])
def test_from_dict_out_of_range_numbers(base_dict, key, value):
    d = dict(base_dict)
    d[key] = [10**400] * len(base_dict["t"]) if value == "huge" else value
    with pytest.raises(ctkrs.ModelFileError):
        m = ctkrs.KernelModel.from_dict(d)
        m.dc_gain  # noqa: B018 - a model that loads must be usable
        m.summary()


@pytest.mark.parametrize("content", ["[" * 100000 + "]" * 100000, '{"format": ' + "1" * 5000 + "}"], ids=["deep", "bigint"])
def test_load_pathological_json(tmp_path, content):
    path = tmp_path / "m.json"
    path.write_text(content)
    with pytest.raises(ctkrs.ModelFileError):
        ctkrs.load(path)


def test_cli_reads_csv_with_bom(tmp_path):
    """A file saved with a byte-order mark (Excel 'CSV UTF-8') reads like any other."""
    t = np.linspace(0.0, 5.0, 40)
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + ("t,y\n" + "\n".join(f"{float(a)!r},{float(1 - np.exp(-a))!r}" for a in t) + "\n").encode())
    p = run_cli(path)
    assert p.returncode == 0, p.stderr
