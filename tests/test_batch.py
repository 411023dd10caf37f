"""identify_many and ``ctkrs batch``: local threads and a real 2-process dask LocalCluster.

Every model is compared with serial ``identify`` through ``to_dict()`` (exact equality: the core
is deterministic, and models cross process boundaries as their versioned dict).
"""

from __future__ import annotations

import argparse
import csv
import logging
import os
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import ctkrs
from ctkrs import datasets
from ctkrs.batch import identify_many
from ctkrs.cli.batch import SUMMARY_COLUMNS, SUMMARY_FILE, add_batch_arguments, batch_main

from conftest import paper_record

STEP = ctkrs.Step(0.5, 1.25)
ORDERS = (1, 2)


@pytest.fixture(scope="module")
def records():
    """Eight small paper-scenario records (uniform and non-uniform), none at a search bound."""
    out = []
    for seed in range(8):
        t, y, _ = paper_record(300 + 40 * seed, uniform=seed % 2 == 0, seed=100 + seed)
        out.append((t, y, STEP))
    return out


@pytest.fixture(scope="module")
def serial(records):
    return [ctkrs.identify(t, y, u, orders=ORDERS).to_dict() for t, y, u in records]


def _bad(records, k):
    """records with record k made unusable (a NaN sample)."""
    t, y, u = records[k]
    y = y.copy()
    y[7] = np.nan
    return records[:k] + [(t, y, u)] + records[k + 1 :]


# -- local (threads) --------------------------------------------------------------------------


def test_import_ctkrs_does_not_import_dask():
    code = "import sys, ctkrs, ctkrs.batch; bad = [m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')]; assert not bad, bad"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=60)


@pytest.mark.parametrize("max_workers", [None, 3])
def test_local_equals_serial(records, serial, max_workers):
    models = identify_many(records, max_workers=max_workers, orders=ORDERS)
    assert [m.to_dict() for m in models] == serial


def test_local_accepts_record_objects_and_generators(records, serial):
    recs = [ctkrs.Record("r", t, y, u, "s", "", "", "test") for t, y, u in records[:3]]
    assert [m.to_dict() for m in identify_many(recs, orders=ORDERS)] == serial[:3]
    assert [m.to_dict() for m in identify_many((r for r in records[:2]), orders=ORDERS)] == serial[:2]
    assert identify_many([], orders=ORDERS) == []


def test_local_errors_return(records, serial):
    out = identify_many(_bad(records, 3), errors="return", orders=ORDERS)
    assert isinstance(out[3], ctkrs.InputError) and "y[7] = nan is not finite" in str(out[3])
    assert [m.to_dict() for k, m in enumerate(out) if k != 3] == serial[:3] + serial[4:]


def test_local_errors_raise_lowest_record(records):
    recs = _bad(_bad(records, 5), 2)
    with pytest.raises(ctkrs.InputError, match=r"^record 2: y\[7\] = nan is not finite") as err:
        identify_many(recs, orders=ORDERS)
    assert err.value.record_index == 2
    assert isinstance(err.value.__cause__, ctkrs.InputError)


def test_malformed_records():
    t, y, _ = paper_record(200, seed=3)
    out = identify_many([(t, y), (t, y, STEP, 1)], errors="return", orders=(1,))
    assert all(isinstance(e, ctkrs.InputError) and "(t, y, input) tuple" in str(e) for e in out)
    with pytest.raises(ctkrs.InputError, match=r"^record 0: .*\(t, y, input\) tuple, got a tuple of length 2"):
        identify_many([(t, y)], orders=(1,))
    out = identify_many([(t, y, "step")], errors="return")
    assert isinstance(out[0], ctkrs.InputError) and "input must be ctkrs.Step" in str(out[0])


def test_bad_arguments(records):
    with pytest.raises(ctkrs.InputError, match="errors must be 'raise' or 'return'"):
        identify_many(records, errors="skip")
    with pytest.raises(TypeError, match="'order'"):
        identify_many(records, order=2)
    with pytest.raises(TypeError, match="the input comes from each record"):
        identify_many(records, input=STEP)
    with pytest.raises(ctkrs.InputError, match="client must be a dask.distributed.Client"):
        identify_many(records, client="tcp://localhost:8786")
    with pytest.raises(ctkrs.InputError, match="max_workers"):
        identify_many(records, max_workers=0)


def test_bound_warnings_are_reissued_once_with_record_numbers():
    rec = datasets.tclab_step()
    # White noise: TCLab's beta then sits on its lower bound (README, "beta bound"), the case under test.
    with pytest.warns(ctkrs.BoundWarning, match="optimum sits on the search bound"), pytest.warns(ctkrs.NoiseWarning):
        serial = ctkrs.identify(rec.t, rec.y, rec.input, orders=(1,), noise="white")
    t, y, _ = paper_record(300, seed=4)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = identify_many([(t, y, STEP), (rec.t, rec.y, rec.input)], orders=(1,), noise="white")
    assert [w.category for w in caught] == [ctkrs.BoundWarning, ctkrs.NoiseWarning]
    assert str(caught[0].message).startswith("1 of 2 records have the optimum on a search bound (records 1):")
    assert out[1].to_dict() == serial.to_dict()


def test_progress_bar(records, capsys):
    identify_many(records[:2], progress=True, orders=ORDERS)
    assert "ctkrs identify_many" in capsys.readouterr().err


# -- dask.distributed --------------------------------------------------------------------------


# dashboard_address=":0": the scheduler always serves HTTP; on its default port 8787 (busy when another cluster
# runs on the machine) it would warn "Port 8787 is already in use", an error under filterwarnings = error.
@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0", silence_logs=logging.CRITICAL
    ) as cluster:
        yield cluster


@pytest.fixture
def client(cluster):
    import distributed

    with distributed.Client(cluster) as client:
        yield client


def test_dask_equals_serial(client, records, serial):
    models = identify_many(records, client=client, orders=ORDERS)
    assert [m.to_dict() for m in models] == serial
    assert all(not m.t.flags.writeable and not m.c.flags.writeable for m in models)
    # identical records share one task; the two slots hold equal models
    twice = identify_many([records[0], records[0]], client=client, orders=ORDERS)
    assert twice[0].to_dict() == twice[1].to_dict() == serial[0]


def test_dask_errors(client, records, serial):
    out = identify_many(_bad(records, 4), client=client, errors="return", orders=ORDERS)
    assert isinstance(out[4], ctkrs.InputError) and "y[7] = nan is not finite" in str(out[4])
    assert [m.to_dict() for k, m in enumerate(out) if k != 4] == serial[:4] + serial[5:]
    with pytest.raises(ctkrs.InputError, match=r"^record 1: y\[7\]") as err:
        identify_many(_bad(_bad(records, 6), 1), client=client, orders=ORDERS)
    assert err.value.record_index == 1


@dataclass(frozen=True)
class _DieOnce(ctkrs.Step):
    """A Step whose first use anywhere kills the process using it (a worker dying mid-task)."""

    marker: str = ""

    def steps(self):
        if not os.path.exists(self.marker):
            Path(self.marker).write_text(str(os.getpid()))
            os._exit(1)
        return super().steps()


def test_dask_worker_killed_mid_batch(client, records, serial, tmp_path):
    before = set(client.run(os.getpid).values())
    marker = tmp_path / "killed"
    killer = _DieOnce(STEP.time, STEP.amplitude, marker=str(marker))
    recs = list(records)
    recs[2] = (recs[2][0], recs[2][1], killer)
    # retries=0: the rerun comes from the scheduler (worker death), not from task retries
    models = identify_many(recs, client=client, orders=ORDERS, retries=0)
    assert [m.to_dict() for m in models] == serial
    died = int(marker.read_text())
    assert died in before  # a worker process really ran record 2 first and died in it
    client.wait_for_workers(2, timeout=30)  # the nanny restarts it
    assert died not in set(client.run(os.getpid).values())


@dataclass(frozen=True)
class _FailOnce(ctkrs.Step):
    """A Step whose first use raises a transient, non-ctkrs error (retried by Dask)."""

    marker: str = ""

    def steps(self):
        if not os.path.exists(self.marker):
            Path(self.marker).write_text("failed")
            raise OSError("transient failure")
        return super().steps()


def test_dask_retries_transient_failures(client, records, serial, tmp_path):
    flaky = _FailOnce(STEP.time, STEP.amplitude, marker=str(tmp_path / "a"))
    out = identify_many([records[0][:2] + (flaky,)], client=client, orders=ORDERS, retries=1)
    assert out[0].to_dict() == serial[0]
    flaky = _FailOnce(STEP.time, STEP.amplitude, marker=str(tmp_path / "b"))
    with pytest.raises(OSError, match="transient failure") as err:  # not a ctkrs error: propagates in either mode
        identify_many([records[0][:2] + (flaky,)], client=client, orders=ORDERS, retries=0, errors="return")
    assert any("record(s) 0" in note for note in getattr(err.value, "__notes__", ["record(s) 0"]))


def test_dask_in_process_threaded_cluster_warnings():
    """Workers as threads of this process (processes=False, 2 threads) share the caller's warning filters: the
    per-record BoundWarnings must not fire inside the tasks, one summary comes back, and no filter leaks."""
    distributed = pytest.importorskip("distributed")
    rec = datasets.tclab_step()
    before = list(warnings.filters)
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=2, dashboard_address=":0",
                                  silence_logs=logging.CRITICAL) as cl, distributed.Client(cl) as c:
        y2 = rec.y + 1e-3  # a second, distinct task
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out = identify_many([(rec.t, rec.y, rec.input), (rec.t, y2, rec.input)], client=c, orders=(1,),
                                noise="white")
    assert [w.category for w in caught] == [ctkrs.BoundWarning, ctkrs.NoiseWarning]
    assert str(caught[0].message).startswith("2 of 2 records have the optimum on a search bound (records 0, 1):")
    assert out[0].at_bound["beta_lower"] and out[1].at_bound["beta_lower"]
    assert warnings.filters == before


# -- ctkrs batch -------------------------------------------------------------------------------


def _write_log(path: Path, t, y):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "T1", "Q1"])
        w.writerows((repr(float(a)), repr(float(b)), "0" if a < 10 else "100") for a, b in zip(t, y))


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Four TCLab logs (first 400 s, step at t = 10 s after 10 s of baseline, different noise) and a bad one."""
    rec = datasets.tclab_step()
    keep = rec.t <= 400
    folder = tmp_path_factory.mktemp("logs")
    rng = np.random.default_rng(7)
    data = {}
    for k in range(4):
        t = np.concatenate([np.arange(0.0, 10.0, 2.0), rec.t[keep] + 10.0])
        y = np.concatenate([np.full(5, rec.y[0]), rec.y[keep]]) + 0.02 * k * rng.standard_normal(t.size)
        _write_log(folder / f"heater_{k}.csv", t, y)
        data[f"heater_{k}"] = (t, y)
    (folder / "broken.csv").write_text("time,T1,Q1\n0,21.0,0\n1,oops,0\n")
    (folder / "notes.txt").write_text("not a log\n")
    return folder, data


def _args(*argv):
    parser = argparse.ArgumentParser(prog="ctkrs batch")
    add_batch_arguments(parser)
    return parser.parse_args(list(argv))


def _check_outputs(out: Path, data, capsys_text):
    u = ctkrs.Step(10.0, 100.0)
    with open(out / SUMMARY_FILE, newline="") as fh:
        rows = {r["file"]: r for r in csv.DictReader(fh)}
        assert tuple(rows[next(iter(rows))]) == SUMMARY_COLUMNS
    assert sorted(rows) == ["broken.csv"] + [f"heater_{k}.csv" for k in range(4)]
    assert "line 3 is not a number: 'oops'" in rows["broken.csv"]["error"] and rows["broken.csv"]["order"] == ""
    for stem, (t, y) in data.items():
        expect = ctkrs.identify(t, y, u, orders=ORDERS)
        model = ctkrs.load(out / f"{stem}.json")
        assert model.to_dict() == expect.to_dict()
        row = rows[f"{stem}.csv"]
        assert row["error"] == "" and int(row["order"]) == expect.order
        assert (float(row["beta"]), float(row["lam"]), float(row["tau"])) == (expect.beta, expect.lam, expect.tau)
        assert float(row["dc_gain"]) == expect.dc_gain
        assert float(row["dc_gain_std"]) == expect.dc_gain_std
        assert float(row["fit_percent"]) == pytest.approx(expect.fit_percent, abs=1e-8)
        assert 0.25 < expect.dc_gain < 0.35  # the published 0.31
    assert not (out / "broken.json").exists() and not (out / "notes.json").exists()
    assert "broken.csv" in capsys_text and "4 of 5 logs identified" in capsys_text


def test_batch_cli_local(logs, tmp_path, capsys):
    folder, data = logs
    out = tmp_path / "models"
    # the logged heater column Q1 (0 -> 100 at t = 10) read as a zero-order hold: the same Step(10, 100)
    args = _args(str(folder), "--time", "time", "--output", "T1", "--input", "Q1", "--orders", "1,2", "--out", str(out))
    assert batch_main(args) == 2  # one log failed: bad data, after writing everything else
    cap = capsys.readouterr()
    _check_outputs(out, data, cap.out + cap.err)
    assert "ctkrs: error:" in cap.err and "broken.csv" in cap.err


def test_batch_cli_on_the_cluster(cluster, logs, tmp_path, capsys):
    folder, data = logs
    out = tmp_path / "models"
    args = _args(str(folder), "--scheduler", cluster.scheduler_address, "--time", "time", "--output", "T1",
                 "--step-time", "10", "--amplitude", "100", "--orders", "1,2", "--out", str(out))
    assert batch_main(args) == 2
    cap = capsys.readouterr()
    _check_outputs(out, data, cap.out + cap.err)


def test_batch_cli_bad_input(tmp_path, logs):
    folder, _ = logs
    common = ["--time", "time", "--output", "T1", "--step-time", "0", "--amplitude", "1", "--out", str(tmp_path / "o")]
    with pytest.raises(ctkrs.InputError, match="is not a folder"):
        batch_main(_args(str(tmp_path / "missing"), *common))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ctkrs.InputError, match=r"no CSV logs \(\*\.csv\)"):
        batch_main(_args(str(tmp_path / "empty"), *common))
    with pytest.raises(ctkrs.InputError, match="--orders must be"):
        batch_main(_args(str(folder), *common, "--orders", "1,x"))
    with pytest.raises(ctkrs.InputError, match="Step amplitude is zero"):
        batch_main(_args(str(folder), *common[:-4], "--amplitude", "0", "--out", str(tmp_path / "o")))
    one = tmp_path / "one"
    one.mkdir()
    (one / "a.csv").write_text("time,T1\n0,1\n1,2\n2,3\n3,4\n")
    assert batch_main(_args(str(one), *common[:2], "--output", "T9", *common[4:])) == 2  # per-log: reported, not raised
    with open(tmp_path / "o" / SUMMARY_FILE, newline="") as fh:
        assert "column(s) 'T9' not found" in next(csv.DictReader(fh))["error"]


def test_batch_cli_without_dask(tmp_path, logs, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    folder, _ = logs
    args = _args(str(folder), "--scheduler", "tcp://scheduler:8786", "--time", "time", "--output", "T1",
                 "--step-time", "0", "--amplitude", "1", "--out", str(tmp_path))
    with pytest.raises(ctkrs.InputError, match=r"pip install 'ctkrs\[dask\]'"):
        batch_main(args)
    with pytest.raises(ImportError, match=r"pip install 'ctkrs\[dask\]'"):
        identify_many([], client=object())
