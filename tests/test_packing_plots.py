"""Packing plots: a readable PNG of the networks (2-D and a 3-D slice) and of the distributions."""
from __future__ import annotations

import numpy as np
import pytest

from thermoopt.packing.plots import plot_distributions, plot_network

PNG = b"\x89PNG\r\n\x1a\n"


def lattice(dim):
    """A square (2-D) or simple cubic (3-D) block of touching spheres with made-up forces and heat."""
    r, n = 1e-3, 3
    grid = np.arange(n) * 2 * r + r
    if dim == 2:
        x = np.array([[a, r, c] for c in grid for a in grid])
    else:
        x = np.array([[a, b, c] for c in grid for b in grid for a in grid])
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    ci, cj = np.nonzero(np.triu(np.isclose(d, 2 * r)))
    ci, cj = list(ci), list(cj)
    for i in range(len(x)):
        if np.isclose(x[i, 2], r):
            ci, cj = ci + [i], cj + [-1]
        if np.isclose(x[i, 2], (2 * n - 1) * r):
            ci, cj = ci + [i], cj + [-2]
    rng = np.random.default_rng(0)
    T = 300 + 100 * x[:, 2] / (2 * n * r)
    T[1] = np.nan
    return x, np.full(len(x), r), T, ci, cj, rng.exponential(1.0, len(ci)), rng.exponential(0.1, len(ci)), \
        (2 * n * r, 2 * n * r if dim == 3 else 2 * r, 2 * n * r)


@pytest.mark.parametrize("dim", [2, 3])
def test_network_png(tmp_path, dim):
    x, r, T, ci, cj, F, Q, box = lattice(dim)
    path = tmp_path / f"net{dim}.png"
    fig = plot_network(x, r, T, ci, cj, F, Q, box, dim, path=path, slice=3e-3 if dim == 3 else None)
    data = path.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000
    assert len(fig.axes) == 3  # force panel, heat panel, colour bar


def test_distributions_png_linear_and_log(tmp_path):
    rng = np.random.default_rng(1)
    for log in (True, False):
        path = tmp_path / f"dist{log}.png"
        plot_distributions(rng.exponential(2.0, 300), rng.normal(0, 1, 300), path=path, log=log)
        assert path.read_bytes().startswith(PNG)
    path = tmp_path / "empty.png"
    plot_distributions([], [0.0], path=path)  # no loaded contacts: says so, does not fail
    assert path.stat().st_size > 1000
