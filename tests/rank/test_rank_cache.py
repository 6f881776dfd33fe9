"""The per-process cache of :func:`symcal.rank.true_rank.true_rank` (issue 14).

A repeated call with the same mechanism, seed, configs and options returns the
earlier result (no new instance, no sampling); anything that can change the result
misses: the seed, the number of configurations, the options, a module setting, the
limbs, and the given geometry of a spec (which is not part of a Mechanism's equality).
A cached result is never shared mutable state, and a refused argument is refused
whether or not an equal-looking one is cached.
"""

from __future__ import annotations

import dataclasses

import pytest
from helpers import EXAMPLES

import symcal.rank.true_rank as rank
from symcal.errors import SpecError
from symcal.model.mechanisms import catalog_mechanism
from symcal.rank.true_rank import clear_true_rank_cache, true_rank
from symcal.targets import parse_spec


@pytest.fixture
def computed(monkeypatch):
    """The list of (mechanism name, seed, configs) of every true rank actually computed."""
    clear_true_rank_cache()
    calls = []
    inner = rank._true_rank

    def counting(mechanism, seed, configs, *args):
        calls.append((mechanism.name, seed, configs))
        return inner(mechanism, seed, configs, *args)

    monkeypatch.setattr(rank, "_true_rank", counting)
    yield calls
    clear_true_rank_cache()


def _same(a, b) -> bool:
    return (a.rank, a.referee_rank, a.gap, a.singular_values, a.configs, a.limbs) == \
        (b.rank, b.referee_rank, b.gap, b.singular_values, b.configs, b.limbs)


def test_a_repeated_call_is_the_cached_result(computed):
    m = catalog_mechanism("3-RPS")
    a = true_rank(m, seed=0, configs=12)
    b = true_rank(catalog_mechanism("3-RPS"), seed=0, configs=12)  # an equal mechanism object
    assert len(computed) == 1
    assert _same(a, b) and a.instance is b.instance
    c = true_rank(m, seed=0, configs=12, cache=False)
    assert len(computed) == 2 and _same(a, c)


@pytest.mark.parametrize("change", [
    {"seed": 1}, {"configs": 13}, {"exact_dependencies": False}, {"grow": False},
])
def test_a_changed_argument_misses(computed, change):
    m = catalog_mechanism("3-RPS")
    base = {"seed": 0, "configs": 12}
    a = true_rank(m, **base)
    b = true_rank(m, **{**base, **change})
    assert len(computed) == 2
    if "seed" in change:
        assert b.instance.seed == 1 and b.singular_values != a.singular_values
    if "configs" in change:
        assert b.configs_requested == 13


def test_a_changed_setting_misses(computed, monkeypatch):
    import symcal.numeric.sampling

    m = catalog_mechanism("3-RPS")
    true_rank(m, seed=0, configs=12)
    monkeypatch.setattr(symcal.numeric.sampling, "COND_MAX", 2e2)
    true_rank(m, seed=0, configs=12)
    assert len(computed) == 2


def test_other_limbs_miss(computed):
    a = true_rank(catalog_mechanism("3-RPS"), seed=0, configs=12)
    b = true_rank(catalog_mechanism("3-PRS"), seed=0, configs=12)
    assert len(computed) == 2 and a.limbs != b.limbs


def test_a_changed_spec_misses(computed):
    """Two specs with equal mechanisms (name and limbs) but different given geometry:
    the second is computed on its own instance, not answered from the first."""
    text = (EXAMPLES / "tripod_rps.toml").read_text(encoding="utf-8")
    moved = text.replace("position = [0.005, 0.010, 0.500]", "position = [0.005, 0.010, 0.520]")
    assert moved != text
    m1, m2 = parse_spec(text, "a.toml"), parse_spec(moved, "a.toml")
    assert m1 == m2 and m1.geometry != m2.geometry  # equality ignores the geometry: the key must not
    a = true_rank(m1, seed=0)
    b = true_rank(m2, seed=0)
    assert len(computed) == 2
    assert a.instance.platform[2, 3] == pytest.approx(0.5) and b.instance.platform[2, 3] == pytest.approx(0.52)
    assert true_rank(m1, seed=0).instance is a.instance and len(computed) == 2
    # the same limbs with no given geometry: a random instance, computed
    c = true_rank(dataclasses.replace(m1, geometry=None), seed=0)
    assert len(computed) == 3 and c.instance.geometry == "random"


def test_a_cached_result_is_not_shared_mutable_state(computed):
    m = catalog_mechanism("6-UPS")
    a = true_rank(m, seed=0, exact_dependencies=False)
    deps = [d for lr in a.limbs for d in lr.dependencies]
    assert deps, "6-UPS has regrouped parameters"
    want = dict(deps[0].combination)
    deps[0].combination.clear()
    deps[0].combination["bogus"] = "1"
    b = true_rank(m, seed=0, exact_dependencies=False)
    assert len(computed) == 1
    assert [d for lr in b.limbs for d in lr.dependencies][0].combination == want


def test_a_refused_seed_is_refused_with_an_equal_one_cached(computed):
    m = catalog_mechanism("3-RPS")
    true_rank(m, seed=1, configs=12)
    with pytest.raises(SpecError):
        true_rank(m, seed=True, configs=12)
    with pytest.raises(SpecError):
        true_rank(m, seed=1, configs=True)


def test_the_mechanisms_own_analysis_is_the_default(computed):
    from symcal.derive.identifiability import analyze_mechanism

    m = catalog_mechanism("3-RPS")
    true_rank(m, seed=0, configs=12, analysis=analyze_mechanism(m))  # the mechanism's own: keyed as None
    true_rank(m, seed=0, configs=12)
    assert len(computed) == 1
