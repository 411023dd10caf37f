"""Time ctkrs.identify_many on many records: serial identify, local threads, a dask LocalCluster.

    python benches/bench_batch.py                     # 200 records of n = 2000 (paper scenario), 2 workers
    python benches/bench_batch.py --records 50 --n 1000 --workers 4

Each record is the paper scenario (``ctkrs.datasets.paper_scenario``) with its own noise seed;
orders (1, 2, 3), method "auto". Every batch result is checked against serial identify bit for bit
(``to_dict()``). Wall times exclude generating the records; the cluster start-up is reported apart.
"""

from __future__ import annotations

import argparse
import logging
import os
import time
import warnings

import ctkrs
from ctkrs.batch import identify_many
from ctkrs.datasets import paper_scenario

STEP = ctkrs.Step(0.5, 1.25)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--records", type=int, default=200)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=2, help="dask worker processes (1 thread each) and local threads")
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # bound/convergence notes are irrelevant for timing

    records = [paper_scenario(args.n, seed=1000 + s)[:2] + (STEP,) for s in range(args.records)]
    print(f"{args.records} records of n = {args.n} (paper scenario), orders (1, 2, 3); {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f} at start", flush=True)

    rows = []
    start = time.perf_counter()
    serial = [ctkrs.identify(t, y, u) for t, y, u in records]
    rows.append(("serial identify (loop)", time.perf_counter() - start, True))
    reference = [m.to_dict() for m in serial]

    start = time.perf_counter()
    local = identify_many(records, max_workers=args.workers)
    rows.append((f"identify_many, {args.workers} local threads", time.perf_counter() - start,
                 [m.to_dict() for m in local] == reference))

    from distributed import Client, LocalCluster

    # Each worker process has its own rayon pool (one thread per CPU by default); the second
    # cluster gives every worker process one rayon thread, i.e. one core, as the docs recommend.
    startup = []
    for label, env in (("default rayon pool", {}), ("RAYON_NUM_THREADS=1", {"RAYON_NUM_THREADS": "1"})):
        start = time.perf_counter()
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                          silence_logs=logging.ERROR, env=env) as cluster, Client(cluster) as client:
            startup.append(time.perf_counter() - start)
            identify_many(records[: args.workers], client=client)  # workers import ctkrs (not timed)
            start = time.perf_counter()
            remote = identify_many(records, client=client)
            rows.append((f"dask {args.workers} workers x 1 thread, {label}", time.perf_counter() - start,
                         [m.to_dict() for m in remote] == reference))

    base = rows[0][1]
    print(f"{'backend':<48} {'wall [s]':>9} {'ms/record':>10} {'speed-up':>9} {'== serial':>10}")
    for name, wall, same in rows:
        print(f"{name:<48} {wall:>9.2f} {1e3 * wall / args.records:>10.1f} {base / wall:>9.2f} {str(same):>10}")
    print(f"(cluster start-up {' s, '.join(f'{x:.1f}' for x in startup)} s, not included; "
          f"load average {os.getloadavg()[0]:.1f} at end)")


if __name__ == "__main__":
    main()
