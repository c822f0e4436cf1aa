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


def _items(specs):
    """cosmic-ray's work items for these (operator, occurrence, line) mutations, each with a fresh
    job id, as `cosmic-ray init` makes them."""
    import uuid

    from cosmic_ray.work_item import MutationSpec, WorkItem

    return [
        WorkItem.single(job_id=uuid.uuid4().hex, mutation=MutationSpec("src/x.py", op, occ, (line, 4), (line, 9)))
        for op, occ, line in specs
    ]


def test_a_sample_is_the_same_mutants_at_every_init_of_the_same_source():
    """Two inits of one source give the same mutants under new job ids: --sample's draw (the same
    seed) picks the same mutants from both, and another seed others."""
    from ll_devtools.mutation import mutant_key, sample_items

    specs = [(f"core/Op{i % 7}", i // 7, 10 + i) for i in range(150)]
    a, b = _items(specs), _items(list(reversed(specs)))
    assert {i.job_id for i in a}.isdisjoint(i.job_id for i in b)

    def drawn(items, seed):
        keep = sample_items(items, 30, seed)
        return {mutant_key(i) for i in items if i.job_id in keep}

    assert len(drawn(a, 17)) == 30
    assert drawn(a, 17) == drawn(b, 17)
    assert drawn(a, 17) != drawn(a, 18)


def test_two_work_items_of_one_mutant_are_refused():
    from ll_devtools.mutation import sample_items

    with pytest.raises(RuntimeError, match="the same span"):
        sample_items(_items([("core/Op", 0, 3), ("core/Op", 0, 3)]), 1, 0)
