"""Gradient-free baseline for robust tuning: CMA-ES (Hansen's covariance matrix adaptation,
from evosax) on the same :class:`~jaxbiman.tuning.RobustObjective` as gradient descent.

Each generation's population is evaluated as one batched call (P gain sets x B training
conditions, vmapped), with ask, evaluate and tell compiled together. The search runs on the
log-gains relative to the initial ones, so ``sigma`` is a relative spread (0.3: about +-35 %).
evosax is an optional dependency: ``pip install 'jaxbiman[baselines]'``.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .tuning import RobustObjective, TuneResult

__all__ = ["tune_cma", "generations_for_budget"]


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


def tune_cma(objective: RobustObjective, *, generations: int = 20, population: int = 16,
             sigma: float = 0.3, seed: int = 0, progress=None) -> TuneResult:
    """Minimise ``objective`` with CMA-ES over the log-gains.

    Args:
        objective: the training cost (gains, conditions, CVaR, bounds), as for gradient descent.
        generations: CMA-ES generations (each evaluates ``population`` gain sets on all B
            training conditions).
        population: gain sets per generation, >= 2.
        sigma: initial step size on the log-gains (a relative spread of the gains).
        seed: PRNG seed of the sampling.
        progress: callable taking one line of text per generation.

    Candidates outside the bounds are projected into them before they are evaluated. Returns a
    :class:`~jaxbiman.tuning.TuneResult` whose ``cost`` is the cost at the initial gains, then
    the best cost found after each generation, and whose ``scenario`` has the best gains;
    ``trace`` holds each generation's mean cost (``population_mean``) and step size (``sigma``).
    """
    if isinstance(generations, bool) or not isinstance(generations, int) or generations < 1:
        raise ValueError(f"tune_cma: generations = {generations!r} is out of range: allowed "
                         f"int >= 1")
    if isinstance(population, bool) or not isinstance(population, int) or population < 2:
        raise ValueError(f"tune_cma: population = {population!r} is out of range: allowed "
                         f"int >= 2")
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"tune_cma: sigma = {sigma!r} is out of range: allowed finite > 0")
    cma_es = _evosax()
    theta0 = objective.theta0()
    flat0, unravel = ravel_pytree(theta0)
    es = cma_es(population_size=population, solution=jnp.zeros_like(flat0))
    params = es.default_params.replace(std_init=jnp.asarray(sigma, flat0.dtype))

    def members(z):  # (P, D) offsets -> {path: (P, ...)} log-gains, projected into the bounds
        return objective.clip(jax.vmap(lambda zi: unravel(flat0 + zi))(z))

    def generation(key, state):
        k_ask, k_tell = jax.random.split(key)
        z, state = es.ask(k_ask, state, params)
        thetas = members(z)
        fitness = objective.population(thetas)
        state, _ = es.tell(k_tell, z, fitness, state, params)
        return state, thetas, fitness

    if progress:
        progress(f"compiling one CMA-ES generation ({population} x {objective.conditions} "
                 f"rollouts x {objective.base.n_steps} steps) ...")
    t0 = time.perf_counter()
    key = jax.random.PRNGKey(seed)
    key, k_init = jax.random.split(key)
    state = es.init(k_init, jnp.zeros_like(flat0), params)
    step = jax.jit(generation).lower(key, state).compile()
    first = jax.jit(objective).lower(theta0).compile()
    compile_seconds = time.perf_counter() - t0
    if progress:
        progress(f"compiled in {compile_seconds:.1f} s")

    t0 = time.perf_counter()
    best_cost, best = float(first(theta0)), theta0
    costs, means, sigmas = [best_cost], [best_cost], [sigma]
    history = {p: [np.exp(np.asarray(v))] for p, v in theta0.items()}
    for g in range(generations):
        key, sub = jax.random.split(key)
        state, thetas, fitness = step(sub, state)
        fitness = np.asarray(fitness)
        if not np.all(np.isfinite(fitness)):
            raise FloatingPointError(f"tune_cma: non-finite cost in generation {g}")
        i = int(np.argmin(fitness))
        if fitness[i] < best_cost:
            best_cost, best = float(fitness[i]), {p: v[i] for p, v in thetas.items()}
        costs.append(best_cost)
        means.append(float(fitness.mean()))
        sigmas.append(float(state.std))
        for p in history:
            history[p].append(np.exp(np.asarray(best[p])))
        if progress:
            elapsed = time.perf_counter() - t0
            left = elapsed / (g + 1) * (generations - g - 1)
            progress(f"generation {g + 1:3d}/{generations}: best {best_cost:.5f}, mean "
                     f"{means[-1]:.5f}  ({elapsed:.1f} s, about {left:.0f} s left)")
    seconds = time.perf_counter() - t0
    forward = objective.steps_per_evaluation * (1 + population * np.arange(generations + 1))
    return TuneResult(objective.scenario(best), np.asarray(costs),
                      {p: np.stack(v) for p, v in history.items()}, seconds, compile_seconds,
                      forward_steps=forward, backward_steps=np.zeros_like(forward),
                      method="cma-es", trace={"population_mean": np.asarray(means),
                                              "sigma": np.asarray(sigmas)})
