"""Property tests (hypothesis) of the EDA updates under adversarial fitness and populations.

For any finite population and any fitness vector (ties, +-inf and NaN mixtures allowed):

* PBILc's new mean is eq. 13, ``(1 - alpha) mu + alpha (x_best + x_2nd - x_worst)`` over the
  finitely ranked individuals (stable ranking, ties by index), clipped to the bounds if any;
  UMDA's is ``(1 - alpha) mu + alpha xbar_Q``; both keep the old distribution when no cost is
  finite;
* the new sigma is eq. 14 (or UMDA's), finite, and positive for alpha < 1 or min_std > 0;
* NaN and inf never reach the state; ``best_fitness`` is the best finite cost seen.

The equation functions are also tested alone (``pbilc_target``, ``pbilc_update_mean``,
``pbilc_update_std`` against numpy in float64), 50 examples for eq. 13 and 50 for eq. 14.

Counts (kept in docs/reliability.md): 50 examples for each of the 2 strategy tests, 30 for the
no-finite-cost test and 30 for the chained generations test.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from edagait_jax import eda

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow],
                derandomize=True)
D = 3
SHAPES = [(4, 2), (4, 4), (7, 3)]  # (P, Q): one compile per shape and bounds
LOWER, UPPER = -5.0, 5.0


@functools.cache
def _strategy(name: str, p: int, q: int, bounded: bool, min_std: float = 0.0) -> eda.Strategy:
    kw = dict(lower=LOWER, upper=UPPER) if bounded else {}
    factory = eda.pbilc if name == "pbilc" else eda.umda
    return factory(D, p, q, learning_rate=0.5, min_std=min_std, **kw)


finite_values = st.floats(-1024.0, 1024.0, allow_nan=False, allow_infinity=False, width=32)
fitness_values = st.one_of(
    st.floats(-1048576.0, 1048576.0, allow_nan=False, allow_infinity=False, width=32),
    st.sampled_from([np.nan, np.inf, -np.inf, 0.0, 1.0, 1.0e3]),  # ties and failures
)


@st.composite
def generations(draw, all_failed: bool = False):
    p, q = draw(st.sampled_from(SHAPES))
    bounded = draw(st.booleans())
    alpha = draw(st.sampled_from([0.01, 0.3, 0.5, 0.999]))
    mean = np.asarray(draw(st.lists(finite_values, min_size=D, max_size=D)), np.float32)
    if bounded:
        mean = np.clip(mean, LOWER, UPPER)
    std = np.asarray(draw(st.lists(st.floats(0.125, 100.0, width=32), min_size=D, max_size=D)),
                     np.float32)
    pop = np.asarray(draw(st.lists(st.lists(finite_values, min_size=D, max_size=D),
                                   min_size=p, max_size=p)), np.float32)
    if draw(st.booleans()):  # many exact ties in the population
        pop[1:] = pop[0]
    if all_failed:
        fit = draw(st.lists(st.sampled_from([np.nan, np.inf, -np.inf]), min_size=p,
                            max_size=p))
    else:
        fit = draw(st.lists(fitness_values, min_size=p, max_size=p))
    return p, q, bounded, alpha, mean, std, pop, np.asarray(fit, np.float32)


def _ranked(fit: np.ndarray) -> tuple[np.ndarray, int]:
    finite = np.isfinite(fit)
    return np.argsort(np.where(finite, fit, np.inf), kind="stable"), int(finite.sum())


def _moments(pop, order, n, q):
    sel = pop[order[: max(min(n, q), 1)]].astype(np.float64)
    return sel.mean(0), sel.std(0)


def _assert_state_clean(state):
    for leaf in jax.tree.leaves(state):
        a = np.asarray(leaf)
        if np.issubdtype(a.dtype, np.floating):
            assert np.all(np.isfinite(a)) or a.shape == (), a
    assert np.all(np.isfinite(np.asarray(state.mean)))
    assert np.all(np.isfinite(np.asarray(state.std)))
    assert not np.isnan(float(state.best_fitness))


def _tol(*arrays):
    return 1e-5 * max(1.0, max(float(np.max(np.abs(a))) for a in arrays))


def _check(name, case):
    p, q, bounded, alpha, mean, std, pop, fit = case
    s = _strategy(name, p, q, bounded)
    state = s.init(None, mean, std, learning_rate=alpha)
    new = s.tell(state, jnp.asarray(pop), jnp.asarray(fit))
    order, n = _ranked(fit)
    _assert_state_clean(new)
    if n == 0:
        np.testing.assert_array_equal(new.mean, state.mean)
        np.testing.assert_array_equal(new.std, state.std)
        return
    m64, s64 = mean.astype(np.float64), std.astype(np.float64)
    alpha = float(np.float32(alpha))  # the state holds alpha in float32
    if name == "pbilc":
        best, second, worst = pop[order[0]], pop[order[min(1, n - 1)]], pop[order[n - 1]]
        target = best.astype(np.float64) + second - worst
    else:
        target, _ = _moments(pop, order, n, q)
    expect = (1 - alpha) * m64 + alpha * target
    if bounded:
        expect = np.clip(expect, LOWER, UPPER)
    np.testing.assert_allclose(new.mean, expect, rtol=1e-5, atol=_tol(expect, m64, target))
    _, sd = _moments(pop, order, n, q)
    sigma = (1 - alpha) * s64 + alpha * sd
    # float32 moments of the selected carry an error ~ eps * |x|, not ~ eps * sigma.
    np.testing.assert_allclose(new.std, sigma, rtol=1e-5, atol=_tol(sigma, s64, sd, pop) * 0.2)
    assert np.all(np.asarray(new.std) > 0)  # alpha < 1 keeps a share of the old sigma
    finite_fit = fit[np.isfinite(fit)]
    assert float(new.best_fitness) == pytest.approx(float(finite_fit.min()))
    i = int(order[0])
    np.testing.assert_array_equal(new.best_solution, pop[i])
    assert int(new.generation) == 1


@functools.cache
def _eq_fns(q: int):
    """Jitted eq. 13 (target and sgd step) and eq. 14 for one Q; alpha is traced."""

    def eq13(pop, fit, mean, alpha):
        order, _, n = eda.rank(fit)
        t = eda.pbilc_target(pop, order, n)
        opt = optax.inject_hyperparams(optax.sgd)(learning_rate=alpha)
        new, _ = eda.pbilc_update_mean(mean, t, opt.init(mean), opt)
        return t, new, mean - alpha * (mean - t)

    def eq14(pop, fit, std, alpha):
        order, _, n = eda.rank(fit)
        return eda.pbilc_update_std(std, pop, order, n, q, alpha)

    return jax.jit(eq13), jax.jit(eq14)


@settings(max_examples=50, **SETTINGS)
@given(generations())
def test_eq13_functions_alone(case):
    """pbilc_target is x_best + x_2nd - x_worst over the finitely ranked (exactly, in float32);
    pbilc_update_mean is eq. 13 (float64 reference) and bit for bit mu - alpha (mu - t)."""
    p, q, _, alpha, mean, _, pop, fit = case
    order, n = _ranked(fit)
    eq13, _ = _eq_fns(q)
    t, new, hand = eq13(jnp.asarray(pop), jnp.asarray(fit), jnp.asarray(mean),
                        jnp.float32(alpha))
    if n == 0:
        return  # meaningless by contract; tell refuses the update
    best, second, worst = pop[order[0]], pop[order[min(1, n - 1)]], pop[order[n - 1]]
    np.testing.assert_array_equal(t, (best + second) - worst)
    np.testing.assert_array_equal(new, hand)
    a = float(np.float32(alpha))
    expect = (1 - a) * mean.astype(np.float64) + a * np.asarray(t, np.float64)
    np.testing.assert_allclose(new, expect, rtol=1e-5, atol=_tol(expect, mean, t))


@settings(max_examples=50, **SETTINGS)
@given(generations())
def test_eq14_function_alone(case):
    """pbilc_update_std is (1 - alpha) sigma + alpha * std (ddof 0) of the min(n, Q) best finite."""
    p, q, _, alpha, _, std, pop, fit = case
    order, n = _ranked(fit)
    _, eq14 = _eq_fns(q)
    sigma = eq14(jnp.asarray(pop), jnp.asarray(fit), jnp.asarray(std), jnp.float32(alpha))
    if n == 0:
        return
    a = float(np.float32(alpha))
    _, sd = _moments(pop, order, n, q)
    expect = (1 - a) * std.astype(np.float64) + a * sd
    np.testing.assert_allclose(sigma, expect, rtol=1e-5, atol=_tol(expect, std, sd, pop) * 0.2)
    assert np.all(np.isfinite(np.asarray(sigma)))


@settings(max_examples=50, **SETTINGS)
@given(generations())
def test_pbilc_tell_is_eq13_eq14_and_clean(case):
    _check("pbilc", case)


@settings(max_examples=50, **SETTINGS)
@given(generations())
def test_umda_tell_fits_the_selected_and_is_clean(case):
    _check("umda", case)


@settings(max_examples=30, **SETTINGS)
@given(generations(all_failed=True), st.sampled_from(["pbilc", "umda"]))
def test_no_finite_cost_keeps_the_distribution(case, name):
    p, q, bounded, alpha, mean, std, pop, fit = case
    s = _strategy(name, p, q, bounded)
    state = s.init(None, mean, std, learning_rate=alpha)
    new = s.tell(state, jnp.asarray(pop), jnp.asarray(fit))
    np.testing.assert_array_equal(new.mean, state.mean)
    np.testing.assert_array_equal(new.std, state.std)
    assert float(new.best_fitness) == np.inf and int(new.generation) == 1


@settings(max_examples=30, **SETTINGS)
@given(st.sampled_from(["pbilc", "umda"]), st.integers(0, 2**31 - 1),
       st.floats(0.0, 1.0), st.booleans())
def test_chained_generations_with_failures_stay_clean(name, seed, fail_rate, bounded):
    """Ask/tell for 5 generations with a random share of NaN/inf costs: the state stays finite,
    sigma positive, samples inside the bounds, best_fitness non-increasing."""
    p, q = 7, 3
    s = _strategy(name, p, q, bounded, 1e-6)
    rng = np.random.default_rng(seed)
    state = s.init(None, np.zeros(D, np.float32), 1.0, learning_rate=0.5)
    key = jax.random.key(seed)
    best = np.inf
    for _ in range(5):
        key, k = jax.random.split(key)
        pop, state = s.ask(k, state)
        pop = np.asarray(pop)
        assert np.all(np.isfinite(pop))
        if bounded:
            assert np.all((pop >= LOWER) & (pop <= UPPER))
        fit = np.sum(pop**2, -1).astype(np.float32)
        fail = rng.random(p) < fail_rate
        fit[fail] = rng.choice([np.nan, np.inf, -np.inf], fail.sum())
        state = s.tell(state, jnp.asarray(pop), jnp.asarray(fit))
        _assert_state_clean(state)
        assert np.all(np.asarray(state.std) >= 1e-6)
        assert float(state.best_fitness) <= best
        best = float(state.best_fitness)


def test_min_std_keeps_sigma_positive_at_alpha_one():
    """With alpha = 1 (UMDA's default) identical selected individuals give sd = 0; min_std > 0
    is what keeps sigma positive."""
    u = eda.umda(D, 4, 2, learning_rate=1.0, min_std=1e-4)
    state = u.init(None, np.zeros(D, np.float32), 1.0)
    new = u.tell(state, jnp.ones((4, D)), jnp.arange(4.0))
    np.testing.assert_allclose(new.std, 1e-4)


def test_sigma_positive_at_alpha_one_without_min_std():
    u = eda.umda(D, 4, 2, learning_rate=1.0, lower=-1.0, upper=1.0)
    state = u.init(None, np.zeros(D, np.float32), 1.0)
    new = u.tell(state, jnp.ones((4, D)), jnp.arange(4.0))  # all at the upper bound
    assert np.all(np.asarray(new.std) > 0)


def test_huge_finite_population_does_not_leak_inf():
    s = eda.pbilc(D, 4, 2, learning_rate=0.5)
    state = s.init(None, np.zeros(D, np.float32), 1.0)
    pop = np.array([[1e30, -1e30, 3e38], [0, 0, 0], [1, 1, 1], [-3e38, 2, 2]], np.float32)
    new = s.tell(state, jnp.asarray(pop), jnp.arange(4.0))
    assert np.all(np.isfinite(np.asarray(new.std))) and np.all(np.isfinite(
        np.asarray(new.mean)))
