"""Shared fixtures: the paper's simulated scenario (paper section 4.1)."""

from __future__ import annotations

import numpy as np
import pytest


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


def paper_system():
    """G0: DC gain 40, real pole at 1 Hz, complex poles at 10 Hz (zeta 0.3), complex zeros at 12 Hz (zeta 0.5)."""
    import control

    s = control.tf("s")
    wp, wz, w1 = 2 * np.pi * 10, 2 * np.pi * 12, 2 * np.pi * 1
    return 40 / (s / w1 + 1) * wp**2 / (s**2 + 2 * 0.3 * wp * s + wp**2) * (s**2 + 2 * 0.5 * wz * s + wz**2) / wz**2


def paper_record(n: int = 2000, *, uniform: bool = True, seed: int = 0, noise: float = 0.02):
    """A 1.25 step at t = 0.5 s, 10 s, noise `noise` x peak; returns t, y, y0 (noise-free)."""
    import control

    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 10.0, n) if uniform else np.sort(rng.uniform(0.0, 10.0, n))
    fine = np.linspace(0.0, 10.0, 40001)
    _, ys = control.step_response(paper_system() * 1.25, T=fine)
    y0 = np.interp(np.clip(t - 0.5, 0.0, None), fine, ys)
    y = y0 + noise * np.max(np.abs(y0)) * rng.standard_normal(n)
    return t, y, y0


@pytest.fixture(scope="session")
def paper_uniform():
    return paper_record(2000, uniform=True, seed=1)


@pytest.fixture(scope="session")
def paper_random():
    return paper_record(2000, uniform=False, seed=2)
