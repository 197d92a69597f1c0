"""The paper's clutter coefficient (section 4.1).

c(P) = -log( mean_i || p_i - (kNN(y)_i, kNN(x)_i) || ): each object's x is predicted by
k-nearest-neighbour regression on the *other* objects' y coordinates (the x values of the
k objects whose y is closest to y_i, averaged), and its y likewise from x. Objects heaped
together are predicted well (small residuals, large c); objects spread over the table are
not. c >= 1.0 counts as cluttered.

The paper gives neither k nor the length unit. We use k = 3 (fewer when fewer other objects
exist) and positions in units of `length_unit` metres (scenario key
`episode.clutter_length_unit`, default 0.7). Why 0.7: the coefficient measures spatial
spread, and in our 0.45 x 0.6 m workspace a heap of 20 YCB-sized objects is nearly as wide
as a spread of 3-7 objects (in metres, heaps of 20 give c of 1.3-1.7, spreads of 3-7 about
1.6 on average), so no unit separates the two cleanly. With 0.7 m the paper's threshold of
1.0 passes about 80 % of 20-object heaps and 5-20 % of 3-7-object spreads (the most spread
ones); the generator's rejection sampling (cheap: geometry only) then keeps cluttered
episodes at c >= 1 and uncluttered ones below. `benchmarks/bench_generation.py` prints the
measured values per setting.
"""

from __future__ import annotations

import numpy as np

CLUTTER_THRESHOLD = 1.0
DEFAULT_K = 3


def clutter_coefficient(positions, k: int = DEFAULT_K, length_unit: float = 1.0) -> float:
    P = np.asarray(positions, dtype=float).reshape(-1, 2) / length_unit
    n = len(P)
    if n < 2:
        raise ValueError("the clutter coefficient needs at least two objects")
    kk = min(k, n - 1)
    residuals = []
    for i in range(n):
        others = np.delete(P, i, axis=0)
        by_y = np.argsort(np.abs(others[:, 1] - P[i, 1]), kind="stable")[:kk]
        by_x = np.argsort(np.abs(others[:, 0] - P[i, 0]), kind="stable")[:kk]
        x_hat = others[by_y, 0].mean()
        y_hat = others[by_x, 1].mean()
        residuals.append(np.hypot(P[i, 0] - x_hat, P[i, 1] - y_hat))
    mean = float(np.mean(residuals))
    return float("inf") if mean == 0.0 else float(-np.log(mean))
