"""Shared fixtures: the paper's simulated scenario (paper section 4.1)."""

from __future__ import annotations

import numpy as np
import pytest

from ctkrs.datasets import paper_scenario as paper_record  # noqa: F401 (imported by the tests)
from ctkrs.datasets import paper_system  # noqa: F401


def method_vectors(tag: str) -> list[tuple]:
    """Rows of tests/data/method_vectors.txt (method.md section 7): ``"kernel"`` gives
    (q, a, b, O(a, b), O(a, a)), ``"likelihood"`` (q, lam, beta, tau, l)."""
    from pathlib import Path

    rows = []
    for line in (Path(__file__).parent / "data" / "method_vectors.txt").read_text().splitlines():
        f = line.split()
        if f and f[0] == tag:
            rows.append((int(f[1]), *map(float, f[2:])))
    return rows


@pytest.fixture(scope="session")
def paper_uniform():
    return paper_record(2000, uniform=True, seed=1)


@pytest.fixture(scope="session")
def paper_random():
    return paper_record(2000, uniform=False, seed=2)
