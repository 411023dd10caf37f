"""``ctkrs batch``: identify every CSV log of a folder with :func:`ctkrs.identify_many`, locally or on Dask.

One ``<log>.json`` model per log and a ``summary.csv`` table (:data:`SUMMARY_COLUMNS`)
in ``--out``; see :mod:`ctkrs.batch` for running on a cluster.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from pathlib import Path
from typing import Any

from ..batch import _identify_many, _reissue_warnings
from ..diagnostics import search_notes
from ..errors import CtkrsError, InputError
from ..model import KernelModel
from .options import add_record_arguments, input_maker, parse_orders, read_log, show_progress

__all__ = ["SUMMARY_COLUMNS", "SUMMARY_FILE", "add_batch_arguments", "batch_main"]

#: Columns of the ``ctkrs batch`` summary table.
SUMMARY_COLUMNS = ("file", "order", "beta", "lam", "tau", "fit_percent", "dc_gain", "dc_gain_std", "error", "warning")
#: Name of the summary table written into ``--out``.
SUMMARY_FILE = "summary.csv"


def add_batch_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``ctkrs batch`` (for :func:`batch_main`); the input options are those of ``ctkrs identify``."""
    parser.add_argument("dir", metavar="DIR", help="folder of CSV logs (*.csv, not recursive)")
    parser.add_argument(
        "--scheduler", metavar="ADDRESS",
        help="dask.distributed scheduler, e.g. tcp://scheduler:8786 (default: local threads); needs ctkrs[dask]",
    )
    add_record_arguments(parser, every_log=True)
    parser.add_argument("--out", required=True, metavar="DIR", help=f"folder for the JSON models and {SUMMARY_FILE}")


def _logs(folder: Path, out: Path) -> list[Path]:
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder; pass a folder of CSV logs")
    summary = (out / SUMMARY_FILE).resolve()
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".csv" and p.is_file() and p.resolve() != summary)
    if not files:
        raise InputError(f"no CSV logs (*.csv) in {folder}")
    seen: dict[str, Path] = {}
    for p in files:
        if p.stem in seen:
            raise InputError(f"{seen[p.stem].name} and {p.name} would both be written to {p.stem}.json; rename one")
        seen[p.stem] = p
    return files


def _connect(address: str) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs dask.distributed: pip install 'ctkrs[dask]'") from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"cannot connect to the dask scheduler at {address}: {e}") from None


def _row(name: str, r: Any) -> dict[str, Any]:
    if isinstance(r, BaseException):
        return {"file": name, "error": str(r)}
    return {
        "file": name,
        "order": r.order,
        "beta": repr(r.beta),
        "lam": repr(r.lam),
        "tau": repr(r.tau),
        "fit_percent": _fit_percent(r),
        "dc_gain": repr(r.dc_gain),
        "dc_gain_std": _dc_gain_std(r),
        "error": "",
        "warning": "; ".join(search_notes(r.at_bound, r.converged)),
    }


def _fit_percent(m: KernelModel) -> str:
    """:attr:`KernelModel.fit_percent` (FIT, eq. 27, on the whole record, MATLAB compare convention), empty for a constant record (FIT undefined)."""
    try:
        return repr(m.fit_percent)
    except CtkrsError:
        return ""


def _dc_gain_std(m: KernelModel) -> str:
    """:attr:`KernelModel.dc_gain_std` (posterior, docs/method.md section 11), empty when it cannot be computed."""
    try:
        return repr(m.dc_gain_std)
    except CtkrsError:
        return ""


def batch_main(args: argparse.Namespace) -> int:
    """``ctkrs batch``: identify every CSV log in ``args.dir``; write ``<log>.json`` per log and ``summary.csv``.

    Returns 0 when every log was identified, 2 when some failed (their messages
    go to stderr and to the ``error`` column). Raises :class:`~ctkrs.InputError`
    for a bad folder, arguments or scheduler address. With ``--quiet`` it prints
    only the files written, one path per line.
    """
    folder, out = Path(args.dir), Path(args.out)
    files = _logs(folder, out)
    orders = parse_orders(getattr(args, "orders", None))
    method = getattr(args, "method", "auto")
    noise = getattr(args, "noise", "auto")
    kernel = getattr(args, "kernel", "ss")
    baseline = getattr(args, "baseline", "auto")
    initial_state = getattr(args, "initial_state", "auto")
    make_input = input_maker(args)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create the output folder {out}: {e.strerror or e}") from None

    client = _connect(args.scheduler) if getattr(args, "scheduler", None) else None  # fail before reading
    try:
        results: list[Any] = [None] * len(files)
        records, where = [], []
        for k, p in enumerate(files):
            try:
                cols = read_log(str(p), args).columns
                records.append((cols[args.time], cols[args.output], make_input(cols[args.time], cols)))
            except CtkrsError as e:
                results[k] = e
                continue
            where.append(k)
        models = _identify_many(
            records, client, "return", show_progress(args), None, 2,
            {"orders": orders, "method": method, "noise": noise, "kernel": kernel, "baseline": baseline,
             "initial_state": initial_state}
        )
    finally:
        if client is not None:
            client.close()
    for k, m in zip(where, models):
        results[k] = m
    _reissue_warnings([(p.name, r) for p, r in zip(files, results)], len(files), "logs")

    rows, written = [], []
    for p, r in zip(files, results):
        if isinstance(r, KernelModel):
            written.append(out / f"{p.stem}.json")
            try:
                r.save(written[-1])
            except OSError as e:
                raise InputError(f"cannot write {written[-1]}: {e.strerror or e}") from None
        rows.append(_row(p.name, r))
    summary = out / SUMMARY_FILE
    tmp = out / f".{SUMMARY_FILE}.tmp-{os.getpid()}"
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=SUMMARY_COLUMNS, restval="")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, summary)

    failed = [(p, r) for p, r in zip(files, results) if not isinstance(r, KernelModel)]
    if getattr(args, "quiet", False):
        print("\n".join(map(str, written + [summary])))
    else:
        print(f"{len(files) - len(failed)} of {len(files)} logs identified: models in {out}, table in {summary}")
    for p, r in failed:
        msg = " ".join(str(r).split())
        print(f"ctkrs: error: {msg if msg.startswith(str(p)) else f'{p}: {msg}'}", file=sys.stderr)
    return 2 if failed else 0
