"""scripts/mutation's sample of mutants (--sample) and the interval its score is printed with."""

from __future__ import annotations

import pytest

from ll_devtools.mutation import sampled, wilson


def test_a_sample_is_k_distinct_ids_the_same_for_the_same_ids_and_seed_in_any_order():
    ids = [f"job{i:03d}" for i in range(200)]
    a = sampled(ids, 40, seed=3)
    assert len(a) == 40 and a <= set(ids)
    assert sampled(list(reversed(ids)), 40, seed=3) == a  # cosmic-ray's order is not part of the draw
    assert sampled(ids, 40, seed=4) != a
    assert sampled(ids, 500, seed=3) == set(ids)  # more than there are: all of them


def test_a_sample_is_uniform_over_the_ids():
    """Every id is drawn about k / n of the time over many seeds (not the first k, not a block)."""
    ids = [f"m{i}" for i in range(50)]
    counts = dict.fromkeys(ids, 0)
    for seed in range(2000):
        for i in sampled(ids, 10, seed):
            counts[i] += 1
    # each id: binomial(2000, 0.2), mean 400, sd about 18: within 5 sd of it
    assert all(310 < c < 490 for c in counts.values()), sorted(counts.values())[:3]


@pytest.mark.parametrize(
    "k, n, lo, hi",
    [
        # Wilson's interval, 95 % (z = 1.96), worked by hand from its formula
        (35, 40, 0.7389, 0.9454),
        (40, 40, 0.9124, 1.0),
        (0, 10, 0.0, 0.2775),
        (50, 100, 0.4038, 0.5962),
    ],
)
def test_the_interval_of_a_samples_score_is_wilsons(k, n, lo, hi):
    got = wilson(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


def test_no_sample_says_nothing():
    assert wilson(0, 0) == (0.0, 1.0)
