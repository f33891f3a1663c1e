"""The fitness bands: the named constants and classify() on each edge."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edagait_jax.objective import bands
from edagait_jax.objective.bands import (
    BAND_NAMES,
    DEFERRED,
    DEFERRED_SPAN,
    FEASIBLE_CAP,
    INFEASIBLE,
    Band,
    classify,
)

EDGES = [  # (fitness, band), by hand
    (0.0, Band.FEASIBLE),
    (0.41, Band.FEASIBLE),
    (499.99, Band.FEASIBLE),
    (500.0, Band.FEASIBLE),  # FEASIBLE_CAP: a feasible gait whose C is capped
    (600.0, Band.FEASIBLE),  # never produced; below every deferred fitness
    (749.99, Band.FEASIBLE),
    (750.0, Band.DEFERRED),  # DEFERRED + min(C, 249) with C = 0
    (750.41, Band.DEFERRED),
    (999.0, Band.DEFERRED),  # DEFERRED + DEFERRED_SPAN: the largest deferred fitness
    (999.999, Band.DEFERRED),
    (1000.0, Band.INFEASIBLE),  # INFEASIBLE + 0 violation (a long-replay fall at its last step)
    (1000.001, Band.INFEASIBLE),
    (1e9, Band.INFEASIBLE),
    (np.inf, Band.INFEASIBLE),
    (-np.inf, Band.INFEASIBLE),  # non-finite: a failed evaluation
    (np.nan, Band.INFEASIBLE),
]


def test_constants_are_the_objectives_numbers():
    assert (INFEASIBLE, FEASIBLE_CAP, DEFERRED, DEFERRED_SPAN) == (1000.0, 500.0, 750.0, 249.0)
    assert FEASIBLE_CAP < DEFERRED < DEFERRED + DEFERRED_SPAN < INFEASIBLE
    assert BAND_NAMES == ("feasible", "deferred", "infeasible")
    assert [BAND_NAMES[b] for b in Band] == [b.name.lower() for b in Band]


@pytest.mark.parametrize(("fitness", "band"), EDGES)
def test_classify_one_value(fitness, band):
    code = classify(fitness)
    assert code.shape == () and code.dtype == np.int8 and Band(code) is band
    assert BAND_NAMES[code] == band.name.lower()
    assert classify(np.float32(fitness)) == band  # float32, as the strategies store fitness


def test_classify_arrays_numpy_and_jax_alike():
    f = np.array([f for f, _ in EDGES], np.float32)
    want = np.array([b for _, b in EDGES], np.int8)
    np.testing.assert_array_equal(classify(f), want)
    np.testing.assert_array_equal(classify(f.reshape(4, 4)), want.reshape(4, 4))
    got = classify(jnp.asarray(f))
    assert isinstance(got, jax.Array)
    np.testing.assert_array_equal(np.asarray(got), want)
    np.testing.assert_array_equal(np.asarray(jax.jit(classify)(jnp.asarray(f))), want)


def test_bands_agree_with_the_objective_and_the_confirmation():
    """combine() puts feasible gaits at or below FEASIBLE_CAP and infeasible ones at or above
    INFEASIBLE; a deferred gait's fitness is DEFERRED + min(C, DEFERRED_SPAN)."""
    from edagait_jax.objective.cost import combine

    for c, violation, band in [(0.3, 0.0, Band.FEASIBLE), (1e6, 0.0, Band.FEASIBLE),
                               (np.inf, 0.0, Band.FEASIBLE), (0.3, 0.0001, Band.INFEASIBLE),
                               (0.3, 5.0, Band.INFEASIBLE)]:
        fitness, _ = combine(c, 0.0, violation, 1.0, 1.0, 1.0)
        assert Band(classify(np.asarray(fitness))) is band, (c, violation)
    for cost in (0.0, 0.3, 248.9, 249.0, 1e6):
        assert Band(classify(DEFERRED + min(cost, DEFERRED_SPAN))) is Band.DEFERRED


def test_the_module_imports_no_jax():
    """bands is light: run files and the command line import it without starting JAX."""
    import subprocess
    import sys

    code = ("import sys, importlib.util as u; "
            f"s = u.spec_from_file_location('b', {bands.__file__!r}); m = u.module_from_spec(s); "
            "s.loader.exec_module(m); assert 'jax' not in sys.modules; "
            "assert m.classify(999.0) == m.Band.DEFERRED")
    subprocess.run([sys.executable, "-c", code], check=True)
