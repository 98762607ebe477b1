"""The estimates over seeds (gbsrl_sb3/report/stats.py): rliable's numbers, cells grouped into one
bootstrap by their number of seeds, no interval with one seed."""

from __future__ import annotations

import math

import numpy as np

from gbsrl_sb3.report.stats import MISSING, improvement_estimates, iqm_per_task, probability_of_improvement, seed_estimates

REPS = 200


def test_statistics_are_rliables():
    from rliable import metrics

    rng = np.random.default_rng(0)
    for n_x, n_y in ((3, 3), (4, 2), (5, 8)):
        x, y = rng.choice([0.5, 0.7, 0.9, 1.0], (n_x, 3)), rng.choice([0.5, 0.7, 0.9, 1.0], (n_y, 3))
        expected = [metrics.probability_of_improvement(x[:, [t]], y[:, [t]]) for t in range(3)]
        np.testing.assert_allclose(probability_of_improvement(x, y), expected)
        np.testing.assert_allclose(iqm_per_task(x), [metrics.aggregate_iqm(x[:, t]) for t in range(3)])


def test_seed_estimates_per_cell_in_input_order():
    samples = {"three": [0.7, 0.8, 0.9], "one": [0.5, math.nan], "none": [math.nan], "same": [0.4, 0.4]}
    out = seed_estimates(samples, reps=REPS)
    assert list(out) == list(samples)
    assert out["three"].n_seeds == 3 and out["three"].mean == np.mean([0.7, 0.8, 0.9])
    assert out["three"].lo <= out["three"].mean <= out["three"].hi
    assert (out["one"].n_seeds, out["one"].mean, out["one"].iqm) == (1, 0.5, 0.5) and math.isnan(out["one"].lo)
    assert out["none"] == MISSING
    assert (out["same"].lo, out["same"].hi, out["same"].iqm) == (0.4, 0.4, 0.4)


def test_improvement_estimates_in_the_shared_cells():
    ref = {(4, 0.3): [0.9, 1.0], (4, 1.0): [0.9, 1.0], (5, 1.0): [0.8], (6, 1.0): [0.5, 0.6]}
    other = {(4, 1.0): [0.1, 0.2, 0.3], (4, 0.3): [0.1, 0.2], (5, 1.0): [0.8, 0.9]}
    out = improvement_estimates(ref, other, reps=REPS)
    assert list(out) == [(4, 1.0), (4, 0.3), (5, 1.0)]  # N ascending, then distance descending
    assert out[(4, 1.0)] == (1.0, 1.0, 1.0) and out[(4, 0.3)] == (1.0, 1.0, 1.0)
    p, lo, hi = out[(5, 1.0)]
    assert p == 0.25 and math.isnan(lo) and math.isnan(hi)  # one seed of the reference: no interval
