"""Gradient-free baseline for robust tuning: CMA-ES (Hansen's covariance matrix adaptation,
from evosax) on the same :class:`~jaxbiman.studies.tuning.RobustObjective` as gradient descent.

Each generation's population is evaluated as one batched call (P gain sets x B training
conditions, vmapped; several independent runs batch together), with ask, evaluate and tell
compiled together. The search runs on the
log-gains relative to the initial ones, so ``sigma`` is a relative spread (0.3: about +-35 %).
evosax is an optional dependency: ``pip install 'jaxbiman[baselines]'``.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..engine.scenarios import get_path
from .tuning import RobustObjective, TuneResult

__all__ = ["tune_cma", "tune_cma_runs", "generations_for_budget", "default_population"]


def _evosax():
    try:
        from evosax.algorithms import CMA_ES
    except ImportError as err:
        raise ImportError("the CMA-ES baseline needs evosax: pip install 'jaxbiman[baselines]' "
                          f"(or pip install evosax); import failed with: {err}") from None
    return CMA_ES


def generations_for_budget(objective: RobustObjective, budget: float, population: int) -> int:
    """Whole generations of ``population`` members that fit in ``budget`` forward two-arm
    steps, after the one evaluation of the initial gains (at least 1)."""
    per_generation = population * objective.steps_per_evaluation
    return max(1, int((budget - objective.steps_per_evaluation) // per_generation))


def default_population(dimensions: int) -> int:
    """Hansen's default population, 4 + floor(3 ln D) (12 for 19 log-gains)."""
    return 4 + int(np.floor(3 * np.log(dimensions)))


def _flat_bounds(objective: RobustObjective, flat0, unravel):
    """(low, high) of the log-gains as flat (D,) arrays (-inf, inf where unbounded)."""
    inf = jnp.full_like(flat0, jnp.inf)
    low = unravel(-inf)
    high = unravel(inf)
    for p, (lo, hi) in objective.log_bounds.items():
        low[p] = jnp.broadcast_to(lo, low[p].shape)
        high[p] = jnp.broadcast_to(hi, high[p].shape)
    return ravel_pytree(low)[0], ravel_pytree(high)[0]


def tune_cma(objective: RobustObjective, *, generations: int = 20,
             population: int | None = None, sigma: float = 0.3, seed: int = 0,
             sigma_max: float | None = None, progress=None) -> TuneResult:
    """Minimise ``objective`` with CMA-ES over the log-gains: one run of :func:`tune_cma_runs`.

    Args:
        objective: the training cost (gains, conditions, CVaR, bounds), as for gradient descent.
        generations: CMA-ES generations (each evaluates ``population`` gain sets on all B
            training conditions).
        population: gain sets per generation, >= 2 (default :func:`default_population`).
        sigma: initial step size on the log-gains (a relative spread of the gains).
        seed: PRNG seed of the sampling.
        sigma_max: cap on the step size (default: a quarter of the narrowest box width in log
            space, ln(100)/4 = 1.15 for [1/10, 10] x the initial gains; none without bounds).
        progress: callable taking one line of text per generation.
    """
    return tune_cma_runs(objective, generations=generations, population=population,
                         sigmas=[sigma], seeds=[seed], sigma_max=sigma_max,
                         progress=progress)[0]


def tune_cma_runs(objective: RobustObjective, *, generations: int = 20,
                  population: int | None = None, sigmas=(0.3,), seeds=(0,),
                  trains: dict | None = None, sigma_max: float | None = None,
                  starts: dict | None = None, progress=None) -> list[TuneResult]:
    """R independent CMA-ES runs on ``objective`` at once (one batched call per generation
    over R x P x B rollouts): run r starts at ``starts`` (``{path: (R, ...)}`` log-gains, e.g.
    a gradient descent's best iterates; default the initial gains) with step ``sigmas[r]``,
    samples with ``seeds[r]`` and trains on ``trains`` (``{path: (R, B)}``; default the
    objective's conditions).

    Boundary handling (Hansen's CMA-ES tutorial, "repair"): each candidate is projected into
    the bounds, evaluated there, and the projected candidate is what ``tell`` receives, so the
    distribution learns from the points it was scored on (telling the unprojected ones makes
    leaving the box free, and the step size then grows past the box). The step size is capped
    at ``sigma_max`` (evosax's ``std_max``; an initial step above it starts at it).

    Returns one :class:`~jaxbiman.studies.tuning.TuneResult` per run whose ``cost`` is the cost at
    the initial gains, then the best cost found after each generation, and whose ``scenario`` has
    the best gains; ``trace`` holds each generation's mean cost (``population_mean``) and step
    size (``sigma``).
    """
    if isinstance(generations, bool) or not isinstance(generations, int) or generations < 1:
        raise ValueError(f"tune_cma: generations = {generations!r} is out of range: allowed "
                         f"int >= 1")
    theta0 = objective.theta0()
    flat0, unravel = ravel_pytree(theta0)
    population = default_population(flat0.size) if population is None else population
    if isinstance(population, bool) or not isinstance(population, int) or population < 2:
        raise ValueError(f"tune_cma: population = {population!r} is out of range: allowed "
                         f"int >= 2")
    sigmas = np.atleast_1d(np.asarray(sigmas, float))
    seeds = np.atleast_1d(np.asarray(seeds, int))
    if not np.all(np.isfinite(sigmas) & (sigmas > 0)):
        raise ValueError(f"tune_cma: sigma = {sigmas.tolist()!r} is out of range: allowed "
                         f"finite > 0")
    n_runs = len(sigmas)
    if len(seeds) != n_runs:
        raise ValueError(f"tune_cma_runs: {n_runs} sigma(s) but {len(seeds)} seed(s)")
    low, high = _flat_bounds(objective, flat0, unravel)
    if sigma_max is None:
        width = float(jnp.min(high - low))
        sigma_max = width / 4 if np.isfinite(width) else 1e8
    if not (np.isfinite(sigma_max) and sigma_max > 0):
        raise ValueError(f"tune_cma: sigma_max = {sigma_max!r} is out of range: allowed "
                         f"finite > 0")
    dtype = flat0.dtype
    trains = trains if trains is not None else objective.repeated_train(n_runs)
    trains = {p: jnp.asarray(v, dtype) for p, v in trains.items()}
    if {np.shape(v)[0] for v in trains.values()} != {n_runs}:
        raise ValueError(f"tune_cma_runs: {n_runs} run(s), but the training draws' leading "
                         f"axes are {[np.shape(v)[0] for v in trains.values()]}")
    caps = None if objective.effort_limit is None else jax.jit(objective.effort_caps)(trains)
    if starts is None:
        mean0 = jnp.zeros((n_runs,) + flat0.shape, dtype)
    else:
        starts = objective.clip({p: jnp.asarray(starts[p], dtype) for p in theta0})
        mean0 = jax.vmap(lambda t: ravel_pytree(t)[0])(starts) - flat0
        if mean0.shape[0] != n_runs:
            raise ValueError(f"tune_cma_runs: {n_runs} run(s), but starts hold "
                             f"{mean0.shape[0]}")
    cma_es = _evosax()
    es = cma_es(population_size=population, solution=jnp.zeros_like(flat0))
    params = es.default_params.replace(std_max=float(sigma_max))
    lo_z, hi_z = low - flat0, high - flat0  # the box in offsets from the initial gains

    def generation(key, state, train, cap):
        k_ask, k_tell = jax.random.split(key)
        z, state = es.ask(k_ask, state, params)
        z = jnp.clip(z, lo_z, hi_z)  # repair: evaluate and tell the projected candidates
        thetas = jax.vmap(lambda zi: unravel(flat0 + zi))(z)
        fitness = objective.population(thetas, train, cap)
        state, _ = es.tell(k_tell, z, fitness, state, params)
        return state, thetas, fitness

    def init(key, mean, sigma):  # a step size above the cap starts at the cap
        sigma = jnp.minimum(sigma, params.std_max)
        return es.init(key, mean, params.replace(std_init=sigma))

    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds))
    keys, k_init = (jnp.stack(k) for k in zip(*(jax.random.split(k) for k in keys),
                                               strict=True))
    if progress:
        progress(f"compiling one CMA-ES generation ({n_runs} run(s) x {population} x "
                 f"{objective.conditions} rollouts x {objective.base.n_steps} steps) ...")
    t0 = time.perf_counter()
    state = jax.jit(jax.vmap(init))(k_init, mean0, jnp.asarray(sigmas, dtype))
    step = jax.jit(jax.vmap(generation)).lower(keys, state, trains, caps).compile()
    starts_theta = jax.vmap(lambda z: unravel(flat0 + z))(mean0)
    first = jax.jit(jax.vmap(objective.cost)).lower(starts_theta, trains, caps).compile()
    compile_seconds = time.perf_counter() - t0
    if progress:
        progress(f"compiled in {compile_seconds:.1f} s")

    t0 = time.perf_counter()
    start = np.asarray(first(starts_theta, trains, caps))
    best_cost = start.copy()
    best = [{p: v[r] for p, v in starts_theta.items()} for r in range(n_runs)]
    costs, means, stds = [start.copy()], [start.copy()], [np.asarray(state.std)]
    history = ({p: [np.stack([np.asarray(get_path(objective.base, p))] * n_runs)]
                for p in theta0} if starts is None  # the initial gains exactly, not exp(log g)
               else {p: [np.exp(np.asarray(v))] for p, v in starts_theta.items()})
    for g in range(generations):
        splits = jax.vmap(jax.random.split)(keys)
        keys, sub = splits[:, 0], splits[:, 1]
        state, thetas, fitness = step(sub, state, trains, caps)
        fitness = np.asarray(fitness)  # (R, P)
        if not np.all(np.isfinite(fitness)):
            raise FloatingPointError(f"tune_cma: non-finite cost in generation {g}")
        for r in range(n_runs):
            i = int(np.argmin(fitness[r]))
            if fitness[r, i] < best_cost[r]:
                best_cost[r] = fitness[r, i]
                best[r] = {p: v[r, i] for p, v in thetas.items()}
        costs.append(best_cost.copy())
        means.append(fitness.mean(axis=1))
        stds.append(np.asarray(state.std))
        for p in history:
            history[p].append(np.stack([np.exp(np.asarray(b[p])) for b in best]))
        if progress:
            elapsed = time.perf_counter() - t0
            left = elapsed / (g + 1) * (generations - g - 1)
            text = (f"best {best_cost[0]:.5f}, mean {means[-1][0]:.5f}" if n_runs == 1 else
                    f"best of each run {best_cost.min():.5f} to {best_cost.max():.5f}")
            progress(f"generation {g + 1:3d}/{generations}: {text}  ({elapsed:.1f} s, about "
                     f"{left:.0f} s left)")
    seconds = time.perf_counter() - t0
    # the population is one vmapped batch, where "auto" runs the fast engine (simulate.evaluate)
    engine = "fast" if objective.engine == "auto" else objective.engine
    forward = objective.steps_per_evaluation * (1 + population * np.arange(generations + 1))
    costs, means, stds = np.stack(costs), np.stack(means), np.stack(stds)
    return [TuneResult(objective.scenario(best[r]), costs[:, r],
                       {p: np.stack(v)[:, r] for p, v in history.items()}, seconds / n_runs,
                       compile_seconds, forward_steps=forward,
                       backward_steps=np.zeros_like(forward), method="cma-es",
                       trace={"population_mean": means[:, r], "sigma": stds[:, r]},
                       engine=engine)
            for r in range(n_runs)]
