"""Many records at once: :func:`identify_many`, on local threads or a Dask cluster (``ctkrs batch``: :mod:`ctkrs.cli.batch`).

One task per record, each an ordinary :func:`ctkrs.identify` call; the results
come back in record order and equal serial ``identify`` bit for bit (the Rust
core is deterministic and does not depend on the thread count).

Locally (``client=None``)
-------------------------
The records run on a thread pool (``max_workers``, default the number of CPUs):
the Rust core releases the GIL, so the threads run in parallel. Nothing beyond
ctkrs itself is needed.

On Dask (``client=`` a ``dask.distributed.Client``)
---------------------------------------------------
``pip install ctkrs[dask]`` (dask is an optional extra; ``import ctkrs`` never
imports it). Each record becomes one pure task (key ``ctkrs-identify-<hash>``)
whose data travel inside the task, so the scheduler can recompute it anywhere:
when a worker dies the scheduler reruns its tasks on the others (up to
``distributed.scheduler.allowed-failures`` times per task), and ``retries=``
reruns a task that raised something other than a ctkrs error (a ctkrs error is
deterministic and is not retried). Models return as their versioned
:meth:`~ctkrs.KernelModel.to_dict` form and are rebuilt with
:meth:`~ctkrs.KernelModel.from_dict`, so a worker with a different ctkrs build
fails loudly rather than silently. Data are deliberately not ``scatter``-ed:
scattered data lost with a worker could not be recomputed.

Running on an existing cluster
------------------------------
Install ctkrs with the extra on the client *and on every worker* (the same
version; workers import ``ctkrs`` to run the tasks)::

    pip install "ctkrs[dask]"

then connect to the scheduler and pass the client::

    from dask.distributed import Client
    import ctkrs

    client = Client("tcp://scheduler:8786")
    models = ctkrs.identify_many(records, client=client, errors="return", progress=True, orders=(1, 2, 3))

or from the command line::

    ctkrs batch logs/ --scheduler tcp://scheduler:8786 --time t --output y --step-time 0 --amplitude 100 --out models/

The records are read on the client and shipped to the workers, which need no
access to the files. Start one single-threaded worker process per core, each
with a one-thread rayon pool (the Rust core's pool; by default every process
would start one thread per CPU and the workers would oversubscribe the
machine)::

    RAYON_NUM_THREADS=1 dask worker tcp://scheduler:8786 --nworkers 4 --nthreads 1

and likewise ``LocalCluster(n_workers=4, threads_per_worker=1, env={"RAYON_NUM_THREADS": "1"})``
on one machine. The results do not depend on it (bit for bit).

Errors and warnings
-------------------
``errors="raise"`` raises the error of the lowest-numbered failing record, as
the same ctkrs error class with ``record i:`` in front of its message (and
``record_index`` set); pending records are cancelled. ``errors="return"`` puts
the :class:`~ctkrs.CtkrsError` in that record's slot and carries on. Anything
that is not a ctkrs error (a worker that kept dying, a bug) always propagates.
The per-record :class:`~ctkrs.BoundWarning`, :class:`~ctkrs.ConvergenceWarning`,
:class:`~ctkrs.InitialStateWarning` and :class:`~ctkrs.NoiseWarning` of ``identify`` are replaced by one warning
per kind listing the record numbers, issued in the calling thread (warnings on
remote workers would be lost, and ``warnings.catch_warnings`` is not
thread-safe). While a batch runs, these warning kinds are silenced
process-wide.
"""

from __future__ import annotations

import contextlib
import inspect
import os
import uuid
import warnings
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import as_completed as _cf_as_completed
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Mapping

import numpy as np

from ._validate import has_ou
from .diagnostics import bound_hits, warn_noise, warn_search
from .errors import BoundWarning, ConvergenceWarning, CtkrsError, InitialStateWarning, InputError, NoiseWarning
from .identify import identify
from .model import KernelModel

__all__ = ["identify_many"]

# Identifies this process: a task that finds the same token runs inside the client's process
# (a threaded LocalCluster), where the caller's warning filters are already set up.
_PROCESS_TOKEN = uuid.uuid4().hex
# Per-update_graph payload: stays well under distributed's large-graph warning (10 MB).
_GRAPH_BATCH_BYTES = 4_000_000

#: The per-model warnings a batch gives once for all its models (_reissue_warnings), not per record.
_REISSUED = (BoundWarning, ConvergenceWarning, NoiseWarning, InitialStateWarning)

_IDENTIFY_PARAMS = frozenset(inspect.signature(identify).parameters) - {"t", "y", "input", "progress"}


# -- tasks (run on worker threads or Dask workers; module-level so they pickle by reference) --


@dataclass(frozen=True, eq=False)
class _Job:
    """One record and the identify arguments: opaque to Dask's graph parser, tokenized by value."""

    t: Any
    y: Any
    input: Any
    kwargs: Mapping[str, Any]


def _identify_job(job: _Job) -> tuple[str, Any]:
    try:
        return ("ok", identify(job.t, job.y, job.input, **job.kwargs))
    except CtkrsError as e:  # deterministic: returned as a value, so Dask does not retry it
        return ("error", e)


def _remote_job(job: _Job, token: str) -> tuple[str, Any]:
    """Dask task: the model travels as its versioned to_dict() form (t, y, c as arrays)."""
    if token == _PROCESS_TOKEN:
        status, value = _identify_job(job)
    else:
        # A worker process of its own: its warnings would only reach its log; the client
        # re-issues them. (With several threads per worker two overlapping catch_warnings can
        # leave this filter in place in the worker process, which is harmless there.)
        with warnings.catch_warnings():
            for w in _REISSUED:
                warnings.simplefilter("ignore", w)
            status, value = _identify_job(job)
    if status == "ok":
        value = _to_wire(value)
    return status, value


def _to_wire(model: KernelModel) -> dict[str, Any]:
    d = model.to_dict()
    d.update(t=model.t, y=model.y, c=model.c)
    return d


# -- the driver -------------------------------------------------------------------------------


class _Results:
    """Slots in record order; in raise mode, tracks the lowest failed index (the cutoff)."""

    def __init__(self, n: int, errors: str) -> None:
        self.slots: list[Any] = [None] * n
        self.resolved = [False] * n
        self.raise_mode = errors == "raise"
        self.cutoff = n  # records at or beyond this index are no longer needed
        self._lo = 0

    def put(self, i: int, status: str, value: Any) -> None:
        self.slots[i] = value
        self.resolved[i] = True
        if status == "error" and self.raise_mode:
            self.cutoff = min(self.cutoff, i)

    def finished(self) -> bool:
        while self._lo < self.cutoff and self.resolved[self._lo]:
            self._lo += 1
        return self._lo >= self.cutoff

    def outcome(self) -> list[Any]:
        if self.cutoff < len(self.slots):
            i = self.cutoff
            raise _with_index(i, self.slots[i]) from self.slots[i]
        return self.slots


def _with_index(i: int, e: CtkrsError) -> CtkrsError:
    try:
        new = type(e)(f"record {i}: {e}")
    except Exception:  # a subclass with another constructor: keep it, noted
        new = e
        _note(new, f"ctkrs.identify_many: raised by record {i}")
    new.record_index = i  # type: ignore[attr-defined]
    return new


def _note(e: BaseException, text: str) -> None:
    if hasattr(e, "add_note"):  # Python >= 3.11
        e.add_note(text)


def _as_float(x: Any) -> Any:
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return x  # identify raises its own InputError on the worker


def _unpack(rec: Any) -> tuple[Any, Any, Any]:
    if not isinstance(rec, (tuple, list)) and all(hasattr(rec, a) for a in ("t", "y", "input")):
        return rec.t, rec.y, rec.input  # e.g. a ctkrs.Record
    try:
        t, y, u = rec
    except (TypeError, ValueError):
        what = type(rec).__name__ + (f" of length {len(rec)}" if hasattr(rec, "__len__") else "")
        raise InputError(f"a record must be a (t, y, input) tuple, got a {what}") from None
    return t, y, u


@contextlib.contextmanager
def _model_warnings_silenced() -> Iterator[None]:
    with warnings.catch_warnings():
        for w in _REISSUED:
            warnings.simplefilter("ignore", w)
        yield


def _reissue_warnings(named: list[tuple[Any, Any]], n: int, what: str) -> None:
    """One BoundWarning / ConvergenceWarning / InitialStateWarning / NoiseWarning for all the models among
    ``named`` (name, result) pairs."""
    models = [(name, m) for name, m in named if isinstance(m, KernelModel)]
    bound = [name for name, m in models if any(m.at_bound.values())]
    hits = sorted({h for _, m in models for h in bound_hits(m.at_bound)})
    stuck = [name for name, m in models if not m.converged]
    warn_search(
        stuck=f"{len(stuck)} of {n} {what} ({_ids(what, stuck)})" if stuck else None,
        bound=f"{len(bound)} of {n} {what} have the optimum on a search bound ({_ids(what, bound)})" if bound else None,
        hits=hits,
        stacklevel=3,
    )
    moving = [name for name, m in models if m.initial_response is not None]
    if moving:
        warnings.warn(
            f"{len(moving)} of {n} {what} do not start at rest ({_ids(what, moving)}): their free response to the input "
            "before the first sample was estimated (model.initial_response); pass initial_state='rest' if they were at rest",
            InitialStateWarning,
            stacklevel=3,
        )
    coloured = [(name, m) for name, m in models if not m.residuals().whiteness.white]
    if coloured:
        warn_noise(
            f"{len(coloured)} of {n} {what} have residuals that are not white ({_ids(what, [c[0] for c in coloured])})",
            ou=all(has_ou(m.noise) for _, m in coloured),
            stacklevel=3,
        )


def _ids(what: str, names: list[Any], limit: int = 20) -> str:
    head = ", ".join(map(str, names[:limit]))
    return f"{what} {head}" + (f" and {len(names) - limit} more" if len(names) > limit else "")


def identify_many(
    records: Iterable[Any],
    *,
    client: Any = None,
    errors: str = "raise",
    progress: bool = False,
    max_workers: int | None = None,
    retries: int = 2,
    **identify_kwargs: Any,
) -> list[Any]:
    """Identify many records, one task per record; the results in record order.

    Parameters
    ----------
    records : iterable of ``(t, y, input)`` tuples (or objects with ``t``, ``y``,
        ``input`` attributes, such as :class:`ctkrs.Record`).
    client : None (a local thread pool) or a ``dask.distributed.Client``
        (needs ``pip install ctkrs[dask]``; see "Running on an existing cluster"
        in this module's documentation).
    errors : ``"raise"``: raise the lowest-numbered failed record's error (same
        class, message prefixed ``record i:``, attribute ``record_index``);
        ``"return"``: put the :class:`~ctkrs.CtkrsError` in the record's slot.
    progress : show a progress bar (tqdm) over the records.
    max_workers : threads of the local pool (default: the number of CPUs); ignored with a client.
    retries : Dask only: reruns of a task that raised something other than a ctkrs
        error. Tasks of a worker that died are rerun by the scheduler regardless.
    **identify_kwargs : passed to :func:`ctkrs.identify` for every record
        (``orders``, ``baseline``, ``method``, ``beta_bounds``, ``r_bounds``).

    Returns a list with one :class:`~ctkrs.KernelModel` (or, with
    ``errors="return"``, a :class:`~ctkrs.CtkrsError`) per record. Each model
    equals ``identify(t, y, input, **identify_kwargs)`` bit for bit.
    """
    slots = _identify_many(records, client, errors, progress, max_workers, retries, identify_kwargs)
    _reissue_warnings([(i, m) for i, m in enumerate(slots)], len(slots), "records")
    return slots


def _identify_many(
    records: Iterable[Any], client: Any, errors: str, progress: bool, max_workers: int | None, retries: int,
    identify_kwargs: dict[str, Any],
) -> list[Any]:
    if errors not in ("raise", "return"):
        raise InputError(f"errors must be 'raise' or 'return', got {errors!r}")
    unknown = sorted(set(identify_kwargs) - _IDENTIFY_PARAMS)
    if unknown:
        extra = " (the input comes from each record)" if "input" in unknown else ""
        raise TypeError(
            f"identify_many() got unexpected keyword argument(s) {', '.join(map(repr, unknown))}{extra}; "
            f"identify accepts {', '.join(sorted(_IDENTIFY_PARAMS))}"
        )
    if max_workers is not None and (not isinstance(max_workers, int) or max_workers < 1):
        raise InputError(f"max_workers must be a positive integer or None, got {max_workers!r}")
    if not isinstance(retries, int) or retries < 0:
        raise InputError(f"retries must be a non-negative integer, got {retries!r}")
    dist = _distributed_for(client) if client is not None else None

    records = list(records)
    res = _Results(len(records), errors)
    jobs: list[tuple[int, _Job]] = []
    for i, rec in enumerate(records):
        try:
            t, y, u = _unpack(rec)
        except InputError as e:
            res.put(i, "error", e)
            continue
        jobs.append((i, _Job(_as_float(t), _as_float(y), u, dict(identify_kwargs))))
    jobs = [(i, job) for i, job in jobs if i < res.cutoff]  # raise mode: a malformed record ends the batch there

    from tqdm.auto import tqdm

    with tqdm(total=len(records), disable=not progress, desc="ctkrs identify_many", unit="record") as bar:
        bar.update(len(records) - len(jobs))
        with _model_warnings_silenced():
            if dist is None:
                _run_local(jobs, res, bar, max_workers)
            else:
                _run_dask(dist, client, jobs, res, bar, retries)
    return res.outcome()


def _distributed_for(client: Any) -> Any:
    try:
        import distributed
    except ImportError as e:
        raise ImportError(
            "identify_many(client=...) runs on dask.distributed, which is not installed; "
            "pip install 'ctkrs[dask]' (on the client and on every worker)"
        ) from e
    if not isinstance(client, distributed.Client):
        raise InputError(f"client must be a dask.distributed.Client or None, got {type(client).__name__}")
    if client.asynchronous:
        raise InputError("identify_many needs a synchronous dask Client (created with asynchronous=False)")
    return distributed


def _run_local(jobs: list[tuple[int, _Job]], res: _Results, bar: Any, max_workers: int | None) -> None:
    if not jobs:
        return
    pool = ThreadPoolExecutor(max_workers=max_workers or os.cpu_count() or 1, thread_name_prefix="ctkrs-identify")
    try:
        futures = {pool.submit(_identify_job, job): i for i, job in jobs}
        for fut in _cf_as_completed(futures):
            i = futures[fut]
            try:
                status, value = fut.result()
            except BaseException as e:
                _note(e, f"ctkrs.identify_many: raised by record {i}")
                raise
            res.put(i, status, value)
            bar.update(1)
            if res.finished():
                break
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(dist: Any, client: Any, jobs: list[tuple[int, _Job]], res: _Results, bar: Any, retries: int) -> None:
    if not jobs:
        return
    size = max(int(getattr(job.t, "nbytes", 0)) + int(getattr(job.y, "nbytes", 0)) for _, job in jobs)
    futures = client.map(
        _remote_job,
        [job for _, job in jobs],
        key="ctkrs-identify",
        pure=True,
        retries=retries,
        batch_size=max(1, _GRAPH_BATCH_BYTES // max(size, 1)),
        token=_PROCESS_TOKEN,
    )
    slots: dict[str, list[int]] = {}  # identical records share one key, hence one task
    unique = []
    for (i, _), fut in zip(jobs, futures):
        if fut.key not in slots:
            slots[fut.key] = []
            unique.append(fut)
        slots[fut.key].append(i)
    try:
        for fut in dist.as_completed(unique):
            idx = slots[fut.key]
            try:
                # result() also waits out a task that was lost with its worker and is being rerun.
                status, value = fut.result()
            except Exception as e:
                _note(e, f"ctkrs.identify_many: raised by the task of record(s) {', '.join(map(str, idx))}")
                raise
            if status == "ok":
                value = KernelModel.from_dict(value)
            for i in idx:
                res.put(i, status, value)
            bar.update(len(idx))
            if res.finished():
                break
    finally:
        for fut in unique:
            fut.release()  # unwanted tasks are dropped by the scheduler (not cancelled for others)
