"""Tests of the EDA strategies (edagait_jax.eda): eqs. 13-14, validation, NaN, vmap, retrace."""

import inspect
import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from edagait_jax import eda
from edagait_jax.loop import run_scan

# A hand-worked generation, P=5, D=3, Q=3, alpha=0.25, mu0=0.5, sigma0=1.
# Fitness has a NaN (x2) and a tie (x0 and x4 at 3.0): ties rank the lower index first, so the
# order is x1 (1.0), x3 (2.0), x0 (3.0), x4 (3.0), x2 (NaN).
# best = x1, second = x3, worst finite = x4 (the NaN x2 is not the worst).
POP = np.array(
    [[0.0, 1.0, 2.0], [1.0, 0.0, -1.0], [2.0, 2.0, 2.0], [-1.0, 1.0, 0.0], [4.0, -2.0, 1.0]],
    np.float32,
)
FIT = np.array([3.0, 1.0, np.nan, 2.0, 3.0], np.float32)
# eq. 13: target = x1 + x3 - x4 = [-4, 3, -2]; mu = 0.75 * 0.5 + 0.25 * target.
MEAN_13 = np.array([-0.625, 1.125, -0.125], np.float32)
# eq. 14: the Q=3 best are x1, x3, x0; per dim values (1,-1,0), (0,1,1), (-1,0,2);
# population stds sqrt(2/3), sqrt(2)/3, sqrt(14)/3 = 0.81649658, 0.47140452, 1.24721913;
# sigma = 0.75 * 1 + 0.25 * sd.
STD_14 = np.array([0.95412415, 0.86785113, 1.06180478], np.float32)


def sphere(x):
    return jnp.sum(x**2, axis=-1)


@pytest.fixture(scope="module")
def small():
    return eda.pbilc(num_dims=3, population_size=5, num_selected=3, learning_rate=0.25)


def test_eqs_13_14_hand_values(small):
    """One tell on the hand-worked generation gives the mean, std and best worked out above."""
    state = small.init(jax.random.key(0), jnp.full(3, 0.5), 1.0)
    new = small.tell(state, jnp.asarray(POP), jnp.asarray(FIT))
    np.testing.assert_allclose(new.mean, MEAN_13, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(new.std, STD_14, rtol=1e-6)
    np.testing.assert_array_equal(new.best_solution, POP[1])
    assert float(new.best_fitness) == 1.0
    assert int(new.generation) == 1


def test_eq_13_target_hand_values():
    """pbilc_target on the hand-worked generation: x1 + x3 - x4, the NaN x2 never the worst."""
    order, _, n = eda.rank(jnp.asarray(FIT))
    np.testing.assert_array_equal(order, [1, 3, 0, 4, 2])
    assert int(n) == 4
    t = eda.pbilc_target(jnp.asarray(POP), order, n)
    np.testing.assert_array_equal(t, [-4.0, 3.0, -2.0])
    # n = 1 and n = 2 give t = x_best (best = second = worst, or second = worst).
    for k in (1, 2):
        np.testing.assert_array_equal(eda.pbilc_target(jnp.asarray(POP), order, k), POP[1])


def test_eq_13_update_mean_hand_values():
    """pbilc_update_mean with sgd(alpha): eq. 13's hand value, and bit for bit mu - a (mu - t)."""
    mu, t, alpha = jnp.full(3, 0.5), jnp.asarray([-4.0, 3.0, -2.0]), 0.25
    opt = optax.sgd(alpha)
    mean, _ = eda.pbilc_update_mean(mu, t, opt.init(mu), opt)
    np.testing.assert_allclose(mean, MEAN_13, rtol=1e-6, atol=1e-7)
    rng = np.random.default_rng(0)
    mu, t = (jnp.asarray(rng.normal(size=64), jnp.float32) for _ in range(2))
    a = jnp.float32(0.1)
    opt = optax.inject_hyperparams(optax.sgd)(learning_rate=a)
    step = jax.jit(lambda m, tt: eda.pbilc_update_mean(m, tt, opt.init(m), opt)[0])
    hand = jax.jit(lambda m, tt: m - a * (m - tt))
    np.testing.assert_array_equal(step(mu, t), hand(mu, t))


def test_eq_14_update_std_hand_values():
    """pbilc_update_std on the hand-worked generation: the Q=3 best x1, x3, x0, ddof 0."""
    order, _, n = eda.rank(jnp.asarray(FIT))
    sigma = eda.pbilc_update_std(jnp.ones(3), jnp.asarray(POP), order, n, 3, 0.25)
    np.testing.assert_allclose(sigma, STD_14, rtol=1e-6)
    # One finite individual: its std is 0, so sigma shrinks to (1 - alpha) sigma.
    order1, _, n1 = eda.rank(jnp.array([jnp.nan, 2.0, jnp.inf, -jnp.inf, jnp.nan]))
    sigma1 = eda.pbilc_update_std(jnp.ones(3), jnp.asarray(POP), order1, n1, 3, 0.25)
    np.testing.assert_allclose(sigma1, np.full(3, 0.75), rtol=1e-6)


def test_eq_13_optax_step_matches_direct_formula():
    """The default optax sgd step equals (1-a) mu + a (xb + x2 - xw) to float32 rounding."""
    d = 16
    s = eda.pbilc(num_dims=d, population_size=12, num_selected=6, learning_rate=0.1)
    state = s.init(jax.random.key(0), jnp.linspace(-2.0, 3.0, d), 0.7)
    pop, state = s.ask(jax.random.key(1), state)
    fit = sphere(pop)
    new = s.tell(state, pop, fit)
    order = np.argsort(np.asarray(fit), kind="stable")
    p = np.asarray(pop)
    target = p[order[0]] + p[order[1]] - p[order[-1]]
    alpha = np.float32(0.1)
    direct = (np.float32(1) - alpha) * np.asarray(state.mean) + alpha * target
    np.testing.assert_allclose(new.mean, direct, rtol=1e-6, atol=1e-6)
    # Bit for bit against eq. 13 hand-written in JAX as ``mu - alpha (mu - target)`` (the
    # algebraically equal form optax's ``mu + (-alpha g)`` computes): the optax machinery adds no
    # rounding of its own. (Against numpy, XLA's fused multiply-add may differ by 1 ulp, and the
    # ``(1 - alpha) mu + alpha target`` form above rounds differently by up to 1 ulp.)
    hand = jax.jit(lambda mu, t, a: mu - a * (mu - t))(state.mean, jnp.asarray(target), alpha)
    np.testing.assert_array_equal(np.asarray(new.mean), np.asarray(hand))


def test_fewer_finite_than_needed(small):
    """One finite individual: eq. 13 moves mu toward it, eq. 14 uses it alone (sd 0)."""
    state = small.init(jax.random.key(0), jnp.full(3, 0.5), 1.0)
    fit = jnp.array([jnp.nan, 2.0, jnp.inf, -jnp.inf, jnp.nan])
    new = small.tell(state, jnp.asarray(POP), fit)
    np.testing.assert_allclose(new.mean, 0.75 * 0.5 + 0.25 * POP[1], rtol=1e-6)
    np.testing.assert_allclose(new.std, np.full(3, 0.75), rtol=1e-6)
    assert float(new.best_fitness) == 2.0


def test_schedule_and_custom_optimizer():
    """A schedule sets alpha per generation; a custom optax optimizer drives the mean."""
    sched = optax.linear_schedule(0.5, 0.1, 4)
    s = eda.pbilc(3, 5, 3, learning_rate=sched)
    state = s.init(jax.random.key(0), jnp.full(3, 0.5), 1.0)
    new = s.tell(state, jnp.asarray(POP), jnp.asarray(FIT))
    assert float(new.alpha) == pytest.approx(0.5)
    new = s.tell(new, jnp.asarray(POP), jnp.asarray(FIT))
    assert float(new.alpha) == pytest.approx(0.4)
    m = eda.pbilc(3, 5, 3, learning_rate=0.25, mean_optimizer=optax.sgd(0.25, momentum=0.9))
    state = m.init(jax.random.key(0), jnp.full(3, 0.5), 1.0)
    new = m.tell(state, jnp.asarray(POP), jnp.asarray(FIT))
    np.testing.assert_allclose(new.mean, MEAN_13, rtol=1e-6, atol=1e-7)  # first step: no momentum
    new2 = m.tell(new, jnp.asarray(POP), jnp.asarray(FIT))
    plain = eda.pbilc(3, 5, 3, learning_rate=0.25)
    p2 = plain.tell(plain.tell(plain.init(None, jnp.full(3, 0.5), 1.0), POP, FIT), POP, FIT)
    assert not np.allclose(new2.mean, p2.mean)  # momentum changed the second step


def test_bounds_and_min_std():
    """Samples and the mean stay within [lower, upper]; sigma never drops below min_std."""
    s = eda.pbilc(3, 5, 3, learning_rate=0.25, lower=-0.5, upper=jnp.array([1.0, 1.0, 0.0]),
                  min_std=0.99)
    state = s.init(jax.random.key(0), jnp.zeros(3), 2.0)
    pop, state = s.ask(jax.random.key(1), state)
    assert np.all(pop >= -0.5) and np.all(pop <= np.array([1.0, 1.0, 0.0]))
    new = s.tell(state, jnp.asarray(POP), jnp.asarray(FIT))
    np.testing.assert_allclose(new.mean, np.clip(MEAN_13 - 0.375, -0.5, [1.0, 1.0, 0.0]),
                               rtol=1e-6, atol=1e-7)
    assert np.all(np.asarray(new.std) >= 0.99)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(num_dims=3, population_size=5, num_selected=6), "num_selected"),
        (dict(num_dims=3, population_size=5, num_selected=1), "num_selected"),
        (dict(num_dims=0, population_size=5, num_selected=2), "num_dims"),
        (dict(num_dims=3, population_size=1, num_selected=2), "population_size"),
        (dict(num_dims=3, population_size=5, num_selected=3, learning_rate=0.0), "learning_rate"),
        (dict(num_dims=3, population_size=5, num_selected=3, learning_rate=1.5), "learning_rate"),
        (dict(num_dims=3, population_size=5, num_selected=3, learning_rate=-0.1),
         "learning_rate"),
        (dict(num_dims=3, population_size=5, num_selected=3, lower=np.zeros(2)), "lower"),
        (dict(num_dims=3, population_size=5, num_selected=3, upper=np.zeros(4)), "upper"),
        (dict(num_dims=3, population_size=5, num_selected=3, lower=1.0, upper=1.0), "lower"),
        (dict(num_dims=3, population_size=5, num_selected=3, min_std=-1.0), "min_std"),
        (dict(num_dims=3, population_size=5, num_selected=3, rel_min_std=-1e-7), "rel_min_std"),
        (dict(num_dims=3, population_size=5, num_selected=3, rel_min_std=1.0), "rel_min_std"),
        (dict(num_dims=3, population_size=5, num_selected=3, rel_min_std=np.nan), "rel_min_std"),
    ],
)
def test_factory_validation(kwargs, match):
    """Every out-of-range factory argument raises a ValueError naming it."""
    with pytest.raises(ValueError, match=match):
        eda.pbilc(**kwargs)


@pytest.mark.parametrize(
    "mean, std, lr, match",
    [
        (np.zeros(3), 0.0, None, "std"),
        (np.zeros(3), np.array([1.0, -1.0, 1.0]), None, "std"),
        (np.zeros(3), np.ones(2), None, "std"),
        (np.zeros(4), 1.0, None, "mean"),
        (np.zeros(3), 1.0, 2.0, "learning_rate"),
    ],
)
def test_init_validation(small, mean, std, lr, match):
    """Bad initial mean/std shapes, non-positive std and a bad alpha override raise ValueError."""
    with pytest.raises(ValueError, match=match):
        small.init(jax.random.key(0), mean, std, learning_rate=lr)


def test_registry_validation():
    """An unknown strategy name raises a ValueError listing the choices."""
    with pytest.raises(ValueError, match="name must be one of"):
        eda.make_strategy("nope", num_dims=3, population_size=5)
    with pytest.raises(ValueError, match="learning_rate"):
        eda.pbilc(3, 5, 3, learning_rate=optax.constant_schedule(0.1)).init(
            None, np.zeros(3), 1.0, learning_rate=0.2
        )


def test_no_retrace_over_generations():
    """ask and tell trace once over several generations (state avals are stable)."""
    s = eda.pbilc(4, 8, 4, learning_rate=0.1)
    ask = jax.jit(chex.assert_max_traces(lambda k, st: s.ask(k, st), n=1))
    tell = jax.jit(chex.assert_max_traces(lambda st, p, f: s.tell(st, p, f), n=1))
    state = s.init(jax.random.key(0), jnp.ones(4), 1.0)
    key = jax.random.key(1)
    for _ in range(5):
        key, k = jax.random.split(key)
        pop, state = ask(k, state)
        state = tell(state, pop, sphere(pop))
    assert int(state.generation) == 5
    for _ in range(5):  # the strategy's own jitted functions, called directly
        key, k = jax.random.split(key)
        pop, state = s.ask(k, state)
        state = s.tell(state, pop, sphere(pop))
    assert s.tell._cache_size() == 1 and s.ask._cache_size() == 1


def test_vmap_seeds_and_learning_rates():
    """8 seeds x 4 learning rates in one vmapped call equal the same runs made alone."""
    s = eda.pbilc(5, 10, 5, learning_rate=0.1)
    mean, std, gens = jnp.full(5, 2.0), 1.0, 15

    def run(key, alpha):
        state, metrics = run_scan(s, sphere, key, mean, std, gens, learning_rate=alpha)
        return state.mean, state.std, metrics["best_so_far"]

    keys = jax.random.split(jax.random.key(0), 8)
    alphas = jnp.array([0.05, 0.1, 0.2, 0.4], jnp.float32)
    kk = jnp.repeat(keys, 4)
    aa = jnp.tile(alphas, 8)
    batched = jax.jit(jax.vmap(run, in_axes=(0, 0)))(kk, aa)
    single = jax.jit(run)
    for i in range(32):
        one = single(kk[i], aa[i])
        for b, o in zip(batched, one, strict=True):
            np.testing.assert_allclose(b[i], o, rtol=1e-6, atol=1e-7)
    # Different learning rates give different runs (the alpha really reaches the update).
    assert not np.allclose(batched[0][0], batched[0][1])


def test_sphere_10d_pbilc_evaluations():
    """PBILc (alpha=0.1, P=20, Q=10) on the 10-D sphere from x0=3, sigma0=1 reaches 1e-3 fast.

    Measured (key 42, 8 seeds): 3,160-3,560 evaluations (158-178 generations; 24 seeds over
    three keys: 3,020-3,560); we assert
    every seed is below 1e-3 within 5,000 evaluations (250 generations) and all by 8,000.
    """
    s = eda.pbilc(10, 20, 10, learning_rate=0.1)
    run = jax.jit(jax.vmap(lambda k: run_scan(s, sphere, k, jnp.full(10, 3.0), 1.0, 400)[1]))
    best = np.asarray(run(jax.random.split(jax.random.key(42), 8))["best_so_far"])  # [8, 400]
    first = np.argmax(best < 1e-3, axis=1) + 1  # generations needed
    assert np.all(best[:, -1] < 1e-3)
    evals = first * 20
    assert np.all(evals <= 5000), evals


STRATEGY_KW = {
    "pbilc": dict(num_selected=10, learning_rate=0.1),
    "umda": dict(num_selected=10, learning_rate=0.5),
    "emna": dict(num_selected=10, learning_rate=0.5),
    "cma_es": {},
    "ga": {},
}


@pytest.mark.parametrize("name", sorted(eda.STRATEGY_INFO))
def test_registry_kwargs_are_what_the_factory_accepts(name):
    """StrategyInfo.kwargs lists the factory's keywords (besides num_dims, population_size)."""
    info = eda.STRATEGY_INFO[name]
    assert eda.STRATEGIES[name] is info.factory and info.description
    if name in ("cma_es", "ga"):
        params = inspect.signature(eda.evosax_strategy).parameters
        assert set(info.kwargs) == {"lower", "upper"} <= set(params)
    else:
        params = inspect.signature(info.factory).parameters
        assert set(info.kwargs) == set(params) - {"num_dims", "population_size"}
    # make_strategy refuses, in one line, each shared keyword a strategy does not take (one
    # given as None is left out), and passes any other keyword on to the factory.
    shared = dict(num_selected=3, learning_rate=0.5, min_std=0.0, rel_min_std=0.0, lower=-9.0,
                  upper=9.0, jitter=1e-8)
    takes = {k: v for k, v in shared.items() if k in info.kwargs}
    ignored = {k: v for k, v in shared.items() if k not in info.kwargs}
    s = eda.make_strategy(name, num_dims=3, population_size=6, **takes,
                          **dict.fromkeys(ignored))
    assert s.name == name
    assert eda.ignored_kwargs(name, shared) == ignored
    with pytest.raises(ValueError) as err:
        eda.make_strategy(name, num_dims=3, population_size=6, **shared)
    line = str(err.value)
    assert "\n" not in line and line.startswith(f"{name} ignores ")
    assert all(f"{k}={v!r}" in line for k, v in ignored.items()), line
    assert not any(re.search(rf"\b{k}=", line) for k in takes), line
    with pytest.raises(TypeError):
        eda.make_strategy(name, num_dims=3, population_size=6, **takes, no_such_kw=1)


def test_make_strategy_names_what_cma_es_ignores():
    with pytest.raises(ValueError, match=r"^cma_es ignores learning_rate=0\.3 \(it has no such "
                                         r"parameter\); leave it out$"):
        eda.make_strategy("cma_es", num_dims=3, population_size=6, learning_rate=0.3)


@pytest.mark.parametrize("name", sorted(eda.STRATEGY_INFO))
def test_every_state_is_a_strategy_state(name):
    """Each strategy's state has the fields of eda.StrategyState, of the shapes it names."""
    s = eda.make_strategy(name, num_dims=3, population_size=8, **STRATEGY_KW_SMALL[name])
    assert isinstance(s, eda.Strategy)
    state = s.init(jax.random.key(0), jnp.array([1.0, -1.0, 0.5]), 0.3)
    assert isinstance(state, eda.StrategyState)
    assert state.mean.shape == state.std.shape == state.best_solution.shape == (3,)
    assert state.generation.shape == state.best_fitness.shape == ()
    assert state.generation.dtype == jnp.int32 and state.best_fitness.dtype == jnp.float32
    population, state = s.ask(jax.random.key(1), state)
    assert isinstance(s.tell(state, population, jnp.arange(8.0)), eda.StrategyState)
    assert not isinstance(object(), eda.StrategyState)


@pytest.mark.parametrize("name", sorted(eda.STRATEGY_INFO))
def test_registry_traced_alpha_and_vmappable_hold(name):
    """traced_alpha: init takes a traced learning rate under vmap (else it refuses one);
    vmappable: a vmapped run_scan over seeds gives the runs made alone."""
    info = eda.STRATEGY_INFO[name]
    s = eda.make_strategy(name, num_dims=3, population_size=8, **STRATEGY_KW_SMALL[name])
    mean = jnp.array([1.0, -1.0, 0.5])
    keys = jax.random.split(jax.random.key(0), 2)
    if info.traced_alpha:
        alphas = jnp.array([0.2, 0.6])
        states = jax.vmap(lambda k, a: s.init(k, mean, 1.0, learning_rate=a))(keys, alphas)
        np.testing.assert_array_equal(states.alpha, alphas)
    else:
        with pytest.raises(ValueError, match="learning_rate"):
            s.init(keys[0], mean, 1.0, learning_rate=0.2)
    assert info.vmappable  # every registered strategy does today; the check below holds it
    run = lambda k: run_scan(s, sphere, k, mean, 1.0, 8)[0].best_fitness
    batched = jax.jit(jax.vmap(run))(keys)
    alone = [float(jax.jit(run)(k)) for k in keys]
    # Two programs, so float32 rounding apart (CMA-ES's 1.4e-5 relative at XLA -O0, the suite's)
    np.testing.assert_allclose(batched, alone, rtol=3e-5)


STRATEGY_KW_SMALL = {"pbilc": {"num_selected": 4}, "umda": {"num_selected": 4},
                     "emna": {"num_selected": 4}, "cma_es": {}, "ga": {}}


@pytest.mark.parametrize("name", ["cma_es", "ga"])
def test_evosax_tell_key_comes_from_the_ask_key(name):
    """The evosax tell key is split off the caller's ask key (kept in the state), not fixed:
    it differs between generations and between ask keys, and repeats for a repeated key."""
    s = eda.make_strategy(name, num_dims=3, population_size=6)
    state = s.init(jax.random.key(0), jnp.zeros(3), 1.0)
    _, a = s.ask(jax.random.key(1), state)
    _, b = s.ask(jax.random.key(2), state)
    _, a2 = s.ask(jax.random.key(1), state)
    expect = jax.random.key_data(jax.random.split(jax.random.key(1))[1])
    np.testing.assert_array_equal(a.tell_key, expect)
    np.testing.assert_array_equal(a.tell_key, a2.tell_key)
    assert not np.array_equal(a.tell_key, b.tell_key)
    assert not np.array_equal(a.tell_key, state.tell_key)


@pytest.mark.parametrize("name", sorted(eda.STRATEGIES))
def test_registered_strategy_improves_sphere(name):
    """Each registered strategy cuts the 5-D sphere cost from 45 to under half in 60 gens."""
    s = eda.make_strategy(name, num_dims=5, population_size=20, **STRATEGY_KW[name])
    state, metrics = jax.jit(lambda k: run_scan(s, sphere, k, jnp.full(5, 3.0), 1.0, 60))(
        jax.random.key(3)
    )
    assert float(state.best_fitness) < 0.5 * 45.0
    assert float(sphere(state.mean)) < 45.0
    for field in ("mean", "std", "best_solution"):
        assert getattr(state, field).shape == (5,)
    assert int(state.generation) == 60


@pytest.mark.parametrize("name", sorted(eda.STRATEGIES))
def test_all_nan_generation_leaves_distribution(name):
    """A generation of only NaN/inf costs changes nothing but the generation counter."""
    s = eda.make_strategy(name, num_dims=3, population_size=6, **(
        {"num_selected": 3} if name in ("pbilc", "umda", "emna") else {}))
    state = s.init(jax.random.key(0), jnp.array([1.0, -1.0, 0.5]), jnp.array([1.0, 0.5, 2.0]))
    pop, state = s.ask(jax.random.key(1), state)
    state = s.tell(state, pop, sphere(pop))  # one normal generation first
    pop, state = s.ask(jax.random.key(2), state)
    bad = jnp.array([jnp.nan, jnp.inf, -jnp.inf, jnp.nan, jnp.nan, jnp.inf])
    new = s.tell(state, pop, bad)
    assert int(new.generation) == int(state.generation) + 1
    same = jax.tree.map(lambda a, b: np.array_equal(a, b, equal_nan=True),
                        new.replace(generation=state.generation), state)
    assert all(jax.tree.leaves(same)), same


@pytest.mark.parametrize("name", sorted(eda.STRATEGIES))
def test_nan_never_leaks_into_state(name):
    """With ~40% NaN/inf costs every generation, the state stays finite and still improves."""
    s = eda.make_strategy(name, num_dims=4, population_size=20, **STRATEGY_KW[name])

    def flaky(x):
        f = sphere(x)
        bad = jnp.abs(jnp.sin(1e3 * x[:, 0])) < 0.4
        return jnp.where(bad, jnp.where(x[:, 1] > 0, jnp.nan, jnp.inf), f)

    state, _ = jax.jit(lambda k: run_scan(s, flaky, k, jnp.full(4, 3.0), 1.0, 30))(
        jax.random.key(5)
    )
    leaves = jax.tree.leaves(state)
    for leaf in leaves:
        if jnp.issubdtype(jnp.asarray(leaf).dtype, jnp.floating):
            if name == "ga" and leaf.ndim == 1 and leaf.shape[0] == 20:
                continue  # the GA archive stores +inf for failed members by design
            assert np.all(np.isfinite(leaf)), (name, leaf)
    assert float(state.best_fitness) < 36.0


# ----------------------------------------------------------------------------------------------
# Degenerate sigma (alpha = 1, coinciding selected) and float32 overflow of the updates.


def test_default_floor_keeps_sigma_positive_at_alpha_one():
    """UMDA (alpha = 1) with the Q selected at one point: sd_Q = 0 exactly. The default relative
    floor keeps sigma at max(2**-23 |mu|, tiny) > 0 instead of 0 forever; rel_min_std=0 opts out
    (the unfloored update) and then sigma is exactly 0."""
    mu = np.array([0.0, 1.0, -3.0], np.float32)
    pop = jnp.broadcast_to(jnp.asarray([0.5, 2.0, -4.0]), (4, 3))  # all 4 identical
    u = eda.umda(3, 4, 2)
    new = u.tell(u.init(None, mu, 1.0), pop, jnp.arange(4.0))
    floor = np.maximum(eda.REL_MIN_STD * np.abs(mu), np.finfo(np.float32).tiny)
    np.testing.assert_array_equal(new.std, floor.astype(np.float32))
    again = u.tell(new, pop, jnp.arange(4.0))  # the floor follows the mean it sampled from
    np.testing.assert_array_equal(again.std, (eda.REL_MIN_STD * np.array([0.5, 2.0, 4.0]))
                                  .astype(np.float32))
    assert np.all(np.asarray(again.std) > 0)
    bare = eda.umda(3, 4, 2, rel_min_std=0.0)
    np.testing.assert_array_equal(bare.tell(bare.init(None, mu, 1.0), pop, jnp.arange(4.0)).std,
                                  0.0)
    # A frozen-looking dimension still samples distinct values after the collapse.
    x, _ = u.ask(jax.random.key(0), again)
    assert len(np.unique(np.asarray(x)[:, 2])) > 1


@pytest.mark.parametrize("factory", [eda.pbilc, eda.umda])
def test_floor_leaves_non_degenerate_updates_bit_exact(factory):
    """Where sigma is above float32 resolution of mu, the default floor changes nothing: the
    default and rel_min_std=0 give bit-identical states over 20 sphere generations."""
    a, b = factory(3, 5, 3, learning_rate=0.25), factory(3, 5, 3, learning_rate=0.25,
                                                        rel_min_std=0.0)
    sa = a.init(None, jnp.full(3, 3.0), 1.0)
    sb = b.init(None, jnp.full(3, 3.0), 1.0)
    key = jax.random.key(3)
    for _ in range(20):
        key, k = jax.random.split(key)
        pa, sa = a.ask(k, sa)
        pb, sb = b.ask(k, sb)
        sa, sb = a.tell(sa, pa, sphere(pa)), b.tell(sb, pb, sphere(pb))
    np.testing.assert_array_equal(sa.mean, sb.mean)
    np.testing.assert_array_equal(sa.std, sb.std)
    assert float(np.min(sa.std)) > 1e-3


HUGE = np.array([[1e30, -1e30, 3e38], [0, 0, 0], [1, 1, 1], [-3e38, 2, 2]], np.float32)


@pytest.mark.parametrize("name", ["pbilc", "umda", "emna"])
def test_overflowing_update_keeps_the_distribution(name):
    """Finite individuals with |x| ~ 1e30-3e38 overflow eq. 13/14 (and UMDA/EMNA moments) in
    float32: the update is refused, mean/std/cov stay as they were, generation and best advance;
    the next ordinary generation updates again."""
    s = eda.make_strategy(name, num_dims=3, population_size=4, num_selected=2, learning_rate=0.5)
    state = s.init(None, np.zeros(3, np.float32), 1.0)
    fit = jnp.arange(4.0)
    new = s.tell(state, jnp.asarray(HUGE), fit)
    np.testing.assert_array_equal(new.mean, state.mean)
    np.testing.assert_array_equal(new.std, state.std)
    if name == "emna":
        np.testing.assert_array_equal(new.cov, state.cov)
    if name == "pbilc":
        for x, y in zip(jax.tree.leaves(new.opt_state), jax.tree.leaves(state.opt_state),
                        strict=True):
            np.testing.assert_array_equal(x, y)
    assert int(new.generation) == 1 and float(new.best_fitness) == 0.0
    np.testing.assert_array_equal(new.best_solution, HUGE[0])
    ordinary = np.repeat(np.array([[2.0], [1.0], [0.0], [0.0]], np.float32), 3, axis=1)
    ok = s.tell(new, jnp.asarray(ordinary), fit)
    assert np.all(np.isfinite(np.asarray(ok.std))) and not np.array_equal(ok.mean, state.mean)


def test_large_but_safe_population_still_updates():
    """|x| ~ 1e15 does not overflow: the update is taken (the guard refuses only inf/NaN)."""
    s = eda.pbilc(3, 4, 2, learning_rate=0.5)
    state = s.init(None, np.zeros(3, np.float32), 1.0)
    pop = np.float32(1e15) * np.repeat(np.arange(4.0, dtype=np.float32)[:, None], 3, axis=1)
    new = s.tell(state, jnp.asarray(pop), jnp.arange(4.0))
    assert np.all(np.isfinite(np.asarray(new.std))) and np.all(np.asarray(new.std) > 1e13)
