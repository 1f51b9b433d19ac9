"""The robust-tuning study: gradient descent against CMA-ES at an equal budget, judged on
held-out conditions, and the error-effort trade-off. Used by ``jaxbiman tune --train``,
``sweeps/tune_robust.py`` and ``notebooks/03_gain_tuning.ipynb``.

Budget: a gradient update on B conditions of N control steps simulates B N two-arm steps
forward and runs them backward; a CMA-ES generation of P members simulates P B N forward.
A backward step is counted as ``backward_cost`` forward steps, measured on the objective
itself (:func:`measure_backward_cost`), as the benchmark measures its gradient "x forward".
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.flatten_util
import numpy as np

from ..engine.scenarios import get_path
from .tuning import RobustObjective, TuneResult, descend, descend_runs, heldout_table

__all__ = ["check_disjoint", "measure_backward_cost", "compare", "pareto", "format_heldout",
           "heldout_line", "format_summary", "write_study", "result_doc", "load_study",
           "random_starts", "replicate", "step_sizes", "aggregate", "format_replicated",
           "batched_backward_cost", "gradient_check", "merge_studies", "hybrid_runs",
           "pareto_limits", "format_effort_front",
           "fraction_labels", "descent_conditions"]


def check_disjoint(base, train: dict, heldout: dict) -> None:
    """Raise ``ValueError`` if a held-out condition equals a training condition (compared on
    the union of their paths, a path a set leaves out taking the base scenario's value).

    This guards against reusing a training draw (or listing a condition twice), nothing more:
    two continuous draws never coincide, so a held-out set from the same box is a fresh draw
    from the same distribution, not a set of conditions far from the training ones."""
    paths = sorted(set(train) | set(heldout))

    def rows(conditions):
        n = len(next(iter(conditions.values())))
        cols = [np.broadcast_to(np.asarray(conditions[p], float), (n,)) if p in conditions
                else np.full(n, float(np.ravel(get_path(base, p))[0])) for p in paths]
        return {tuple(np.round(r, 12)) for r in np.stack(cols, axis=1)}

    common = rows(train) & rows(heldout)
    if common:
        example = dict(zip(paths, map(float, next(iter(common))), strict=True))
        raise ValueError(f"held-out and training conditions overlap in {len(common)} "
                         f"condition(s), e.g. {example}; draw the held-out set with another "
                         f"seed or range")


def measure_backward_cost(objective: RobustObjective, repeats: int = 2) -> dict:
    """Time one evaluation and one ``value_and_grad`` of ``objective`` at its initial gains
    (compiled first, best of ``repeats``). Returns ``forward_s``, ``gradient_s``,
    ``forward_compile_s``, ``gradient_compile_s`` and ``backward_cost`` = gradient_s /
    forward_s - 1, the price of one backward step in forward steps."""
    theta = objective.theta0()
    out = {}
    for name, fn in (("forward", objective), ("gradient", jax.value_and_grad(objective))):
        t0 = time.perf_counter()
        compiled = jax.jit(fn).lower(theta).compile()
        out[f"{name}_compile_s"] = time.perf_counter() - t0
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(theta))
            best = min(best, time.perf_counter() - t0)
        out[f"{name}_s"] = best
    out["backward_cost"] = max(out["gradient_s"] / out["forward_s"] - 1.0, 0.0)
    return out


def compare(objective: RobustObjective, heldout: dict, *, steps: int = 30,
            learning_rate: float = 0.05, cma: bool = True, cma_budget_factor: float = 1.0,
            population: int | None = None, sigma: float = 0.3, seed: int = 0,
            backward_cost: float | None = None, heldout_engine: str = "reference",
            cma_engine: str | None = None, hybrid: dict | None = None,
            reject: float | None = None, linesearch: str | None = None,
            progress=None) -> dict:
    """Tune ``objective`` by gradient descent (``steps`` updates; ``reject``: step rejection,
    ``linesearch``: a line search, as for :func:`~jaxbiman.studies.tuning.descend_runs`); with
    ``cma``, also by CMA-ES on ``cma_budget_factor`` times the gradient's budget; with
    ``hybrid`` (keyword arguments of :func:`hybrid_runs`, e.g. ``{}``), also by gradient then
    CMA-ES at the gradient's budget. Compare the paper's (initial) and the tuned gains on
    ``heldout`` (``{group: {path: (N,) values}}``, or one ``{path: values}`` set).

    Returns a dict: ``gradient``, ``cma`` and ``hybrid``
    (:class:`~jaxbiman.studies.tuning.TuneResult` or None),
    ``timing`` (:func:`measure_backward_cost`, or ``{"backward_cost": given}``),
    ``equal_budget`` (forward-step equivalents of the gradient run, and CMA-ES's best cost
    within it) and ``heldout`` (``{group: heldout_table}`` of the paper gains, the gradient's,
    CMA-ES's best within the equal budget and, if it ran longer, its best at the end).
    """
    say = progress or (lambda _: None)
    groups = heldout if all(isinstance(v, dict) for v in heldout.values()) else {
        "held out": heldout}
    for conditions in groups.values():
        check_disjoint(objective.base, objective.train, conditions)
    if backward_cost is None:
        say("timing one forward and one gradient evaluation of the training cost ...")
        timing = measure_backward_cost(objective)
        say(f"a backward step costs {timing['backward_cost']:.2f} forward steps")
    else:
        timing = {"backward_cost": float(backward_cost)}
    r = timing["backward_cost"]
    (gradient,) = descend_runs(objective, steps=steps, learning_rates=[learning_rate],
                               reject=reject, linesearch=linesearch, progress=progress)
    budget = float(gradient.budget(r)[-1])
    hybrid_result = None
    if hybrid is not None:
        say(f"gradient, then CMA-ES, at the gradient's budget of {budget:.3g} steps")
        (hybrid_result,) = hybrid_runs(objective, budget=budget, backward_cost=r,
                                       learning_rates=[learning_rate], reject=reject,
                                       seeds=[seed], population=population,
                                       progress=progress, **hybrid)
    cma_result, within = None, None
    if cma:
        from .cmaes import default_population, generations_for_budget, tune_cma

        if population is None:
            population = default_population(sum(np.size(v) for v in objective.theta0().values()))
        generations = generations_for_budget(objective, cma_budget_factor * budget, population)
        say(f"CMA-ES: {generations} generations of {population} "
            f"({cma_budget_factor:g} x the gradient's budget of {budget:.3g} steps)")
        cma_objective = objective if cma_engine is None else dataclasses.replace(
            objective, engine=cma_engine)
        cma_result = tune_cma(cma_objective, generations=generations, population=population,
                              sigma=sigma, seed=seed, progress=progress)
        k = int(np.flatnonzero(cma_result.budget(r) <= budget * (1 + 1e-9))[-1])
        within = float(cma_result.cost[k])
        at_budget = objective.base.with_gains(
            {p: v[k].tolist() for p, v in cma_result.params.items()})
    scenarios = {"paper gains": objective.base, "gradient (Adam)": gradient.scenario}
    if hybrid_result is not None:
        scenarios["Adam, then CMA-ES"] = hybrid_result.scenario
    if cma_result is not None:
        scenarios["CMA-ES at the equal budget"] = at_budget
        if k < len(cma_result.cost) - 1:
            scenarios[f"CMA-ES, {cma_budget_factor:g} x budget"] = cma_result.scenario
    tables = {}
    for group, conditions in groups.items():
        say(f"held-out set {group!r}: {len(next(iter(conditions.values())))} conditions")
        tables[group] = heldout_table(scenarios, conditions, engine=heldout_engine)
    return {"gradient": gradient, "cma": cma_result, "hybrid": hybrid_result, "timing": timing,
            "equal_budget": {"forward_steps": budget,
                             "gradient_cost": float(np.min(gradient.cost)),
                             "cma_cost": within},
            "heldout": tables}


def pareto(objective: RobustObjective, weights, *, steps: int = 15,
           learning_rate: float = 0.05, conditions: dict | None = None,
           progress=None) -> list[dict]:
    """Tune at each effort weight in ``weights`` (a fresh descent from the base gains each)
    and report the error-effort trade-off on ``conditions`` (default: the training set):
    per weight the :func:`~jaxbiman.studies.tuning.heldout_table` row (success rate, mean and worst
    RMS ||eps_x||, mean effort) before (``initial``) and after (``tuned``), and the gains."""
    conditions = objective.train if conditions is None else conditions
    initial = heldout_table({"initial": objective.base}, conditions)["initial"]
    rows = []
    for w in weights:
        obj = dataclasses.replace(objective, effort_weight=float(w))
        if progress:
            progress(f"effort weight {w:g}")
        res = descend(obj, steps=steps, learning_rate=learning_rate, progress=progress)
        rows.append({"effort_weight": float(w), "cost": [float(res.cost[0]),
                                                         float(res.cost[-1])],
                     "initial": initial,
                     "tuned": heldout_table({"tuned": res.scenario}, conditions)["tuned"],
                     "gains": res.gains()})
    return rows


def pareto_limits(objective: RobustObjective, limits, heldout: dict, tune,
                  progress=None) -> list[dict]:
    """The error-effort front over effort caps: for each ``limit`` in ``limits``, ``tune``
    (``RobustObjective -> TuneResult``, e.g. one CMA-ES or hybrid run) on ``objective`` with
    ``effort_limit=limit``, its gains judged on every held-out group (``{group:
    conditions}``). Returns one row per limit: ``effort_limit``, ``train_cost``, ``gains``,
    ``initial`` and ``tuned`` (the :func:`~jaxbiman.studies.tuning.heldout_table` rows of the paper
    gains and the tuned ones, per group)."""
    initial = {g: heldout_table({"paper gains": objective.base}, c)["paper gains"]
               for g, c in heldout.items()}
    rows = []
    for limit in limits:
        if progress:
            progress(f"effort cap {limit:g} x the paper gains'")
        res = tune(dataclasses.replace(objective, effort_limit=float(limit)))
        tuned = {g: heldout_table({"tuned": res.scenario}, c)["tuned"]
                 for g, c in heldout.items()}
        rows.append({"effort_limit": float(limit), "train_cost": float(np.min(res.cost)),
                     "gains": res.gains(), "initial": initial, "tuned": tuned})
    return rows


def format_effort_front(fronts: dict) -> str:
    """:func:`pareto_limits` rows per method (``{label: rows}``) as a markdown table: per
    effort cap the training cost and, per held-out group, the mean RMS pose error (mm) and
    the mean effort relative to the paper gains'; the paper gains first."""
    first = next(iter(fronts.values()))[0]
    groups = list(first["initial"])
    head = ("| method | effort cap | training cost | "
            + " | ".join(f"{g}: pose error (mm) | effort / paper's" for g in groups) + " |")
    lines = [head, "|---|---|---|" + "---|---|" * len(groups),
             "| paper gains | - | - | " + " | ".join(
                 f"{_f(first['initial'][g]['mean_error_mm'], '.3f')} | 1" for g in groups)
             + " |"]
    for label, rows in fronts.items():
        for r in rows:
            cells = []
            for g in groups:
                t, i = r["tuned"][g], r["initial"][g]
                ratio = (None if t["mean_effort"] is None or i["mean_effort"] is None
                         else t["mean_effort"] / i["mean_effort"])
                cells.append(f"{_f(t['mean_error_mm'], '.3f')} | {_f(ratio, '.2f')}")
            lines.append(f"| {label} | {r['effort_limit']:g}x | {r['train_cost']:.4f} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _f(x, fmt):
    return "-" if x is None else format(x, fmt)


HELDOUT_HEADER = ["| gains | success | mean RMS pose error (mm) | worst (mm) | mean RMS position "
                  "error (mm) | worst (mm) | mean RMS orientation error (mrad) | mean RMS ‖ε_x‖ "
                  "(own κ) | mean effort (N² m² s) |", "|---|---|---|---|---|---|---|---|---|"]


def heldout_line(label: str, row: dict) -> str:
    """One markdown row of :data:`HELDOUT_HEADER` from a
    :func:`~jaxbiman.studies.tuning.heldout_row`."""
    return (f"| {label} | {row['success_rate']:.0%} | {_f(row['mean_error_mm'], '.3f')} | "
            f"{_f(row['worst_error_mm'], '.3f')} | {_f(row['mean_position_mm'], '.3f')} | "
            f"{_f(row['worst_position_mm'], '.3f')} | {_f(row['mean_orientation_mrad'], '.3f')} "
            f"| {_f(row['mean_eps_x'], '.4f')} | {_f(row['mean_effort'], '.4g')} |")


def format_heldout(tables: dict) -> str:
    """The held-out tables (``compare(...)["heldout"]``) as markdown. The pose error (position
    and 0.1 m/rad x orientation) is what tuning minimises; ε_x is shown for reference only, as
    its scale moves with each gain set's own kappa."""
    lines = []
    for group, table in tables.items():
        n = next(iter(table.values()))["conditions"]
        lines += [f"**{group}** ({n} conditions; errors and effort over the completed runs)", "",
                  *HELDOUT_HEADER]
        lines += [heldout_line(label, row) for label, row in table.items()]
        lines.append("")
    return "\n".join(lines)


def format_summary(study: dict, pareto_rows: list | None = None) -> str:
    """A :func:`compare` result (and :func:`pareto` rows) as a markdown report: the set-up,
    training cost against budget for both methods, the held-out tables and the trade-off."""
    g, c = study["gradient"], study["cma"]
    r = study["timing"]["backward_cost"]
    eq = study["equal_budget"]
    lines = ["## Training cost", "",
             f"Tuned: {', '.join(g.params)} ({sum(np.size(v[0]) for v in g.params.values())} "
             f"log-gains). A backward step costs {r:.2f} forward steps (measured: "
             + (f"forward {study['timing']['forward_s']:.2f} s, value and gradient "
                f"{study['timing']['gradient_s']:.2f} s" if "forward_s" in study["timing"]
                else "given") + ").", "",
             "| method | budget (forward two-arm steps) | training cost | wall time (run + "
             "compile) |", "|---|---|---|---|",
             f"| paper gains | - | {g.cost[0]:.5f} | - |",
             f"| gradient (Adam), {len(g.cost) - 1} updates | {g.budget(r)[-1]:.3g} | "
             f"{g.cost[-1]:.5f} | {g.seconds:.0f} s + {g.compile_seconds:.0f} s |"]
    if c is not None:
        gens = len(c.cost) - 1
        members = int(round((c.forward_steps[1] - c.forward_steps[0]) / c.forward_steps[0]))
        lines += [f"| CMA-ES at the equal budget | {eq['forward_steps']:.3g} | "
                  f"{eq['cma_cost']:.5f} | - |",
                  f"| CMA-ES, {gens} generations of {members} | "
                  f"{c.budget(r)[-1]:.3g} | {c.cost[-1]:.5f} | {c.seconds:.0f} s + "
                  f"{c.compile_seconds:.0f} s |"]
        better = "gradient descent" if eq["gradient_cost"] < eq["cma_cost"] else "CMA-ES"
        lines += ["", f"At the equal budget {better} reaches the lower training cost."]
    lines += ["", "## Held out", "", format_heldout(study["heldout"])]
    if pareto_rows:
        lines += ["## Error-effort trade-off", "",
                  "| effort weight | success | mean RMS pose error (mm) | mean effort "
                  "(N² m² s) |", "|---|---|---|---|"]
        start = pareto_rows[0]["initial"]
        lines.append(f"| paper gains | {start['success_rate']:.0%} | "
                     f"{_f(start['mean_error_mm'], '.3f')} | {_f(start['mean_effort'], '.4g')} |")
        for row in pareto_rows:
            t = row["tuned"]
            lines.append(f"| {row['effort_weight']:g} | {t['success_rate']:.0%} | "
                         f"{_f(t['mean_error_mm'], '.3f')} | {_f(t['mean_effort'], '.4g')} |")
    return "\n".join(lines) + "\n"


def result_doc(res: TuneResult, backward_cost: float) -> dict:
    """A tuning result as JSON-able plain data: method, gains (loadable back with
    ``Scenario.with_gains``), initial gains, cost history and budget."""
    return {"method": res.method, "gains": res.gains(),
            "initial": {p: v[0].tolist() for p, v in res.params.items()},
            "cost": res.cost.tolist(), "forward_steps": res.forward_steps.tolist(),
            "backward_steps": res.backward_steps.tolist(),
            "budget": res.budget(backward_cost).tolist(), "seconds": res.seconds,
            "params": {p: v.tolist() for p, v in res.params.items()},
            "compile_seconds": res.compile_seconds, "engine": res.engine,
            **{k: np.asarray(v).tolist() for k, v in res.trace.items()}}


def write_study(out, study: dict, *, pareto_rows: list | None = None, dpi: int = 90,
                full_scenario=None, meta: dict | None = None) -> list:
    """Write a :func:`compare` result (and optionally :func:`pareto` rows) to ``out``:
    tuned.json (gradient; with ``meta``'s entries, e.g. the scenario's name), tuned_cma.json,
    tuned_scenario.json (the tuned gains on ``full_scenario``, e.g. the untruncated horizon;
    default the tuned scenario itself), heldout.md, heldout.json, cost.png, and
    pareto.json/pareto.png. Returns the paths written."""
    from ..views import plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    r = study["timing"]["backward_cost"]
    written = []

    def put(name, text):
        (out / name).write_text(text)
        written.append(out / name)

    put("tuned.json", json.dumps({**(meta or {}), **result_doc(study["gradient"], r),
                                  "timing": study["timing"],
                                  "equal_budget": study["equal_budget"]}, indent=1))
    tuned = study["gradient"].scenario if full_scenario is None else \
        full_scenario.with_gains(study["gradient"].gains())
    put("tuned_scenario.json", json.dumps(tuned.to_dict(), indent=1))
    if study["cma"] is not None:
        put("tuned_cma.json", json.dumps(result_doc(study["cma"], r), indent=1))
    if study.get("hybrid") is not None:
        put("tuned_hybrid.json", json.dumps(result_doc(study["hybrid"], r), indent=1))
    put("heldout.json", json.dumps(study["heldout"], indent=1))
    put("heldout.md", format_heldout(study["heldout"]))
    runs = {"gradient (Adam)": study["gradient"]}
    if study["cma"] is not None:
        runs["CMA-ES (best so far)"] = study["cma"]
    if study.get("hybrid") is not None:
        runs["Adam, then CMA-ES"] = study["hybrid"]
    fig = plots.fig_tuning_cost(runs, r, equal_budget=study["equal_budget"]["forward_steps"])
    fig.savefig(out / "cost.png", dpi=dpi)
    written.append(out / "cost.png")
    if pareto_rows:
        put("pareto.json", json.dumps(pareto_rows, indent=1))
        fig = plots.fig_pareto(pareto_rows)
        fig.savefig(out / "pareto.png", dpi=dpi)
        written.append(out / "pareto.png")
    plots.plt.close("all")
    return written


def _result_from_doc(doc: dict, scenario) -> TuneResult:
    trace = {k: np.asarray(doc[k]) for k in ("population_mean", "sigma", "phase") if k in doc}
    return TuneResult(scenario.with_gains(doc["gains"]), np.asarray(doc["cost"]),
                      {p: np.asarray(v) for p, v in doc["params"].items()}, doc["seconds"],
                      doc["compile_seconds"], forward_steps=np.asarray(doc["forward_steps"]),
                      backward_steps=np.asarray(doc["backward_steps"]), method=doc["method"],
                      trace=trace, engine=doc.get("engine"))


def load_study(out) -> tuple[dict, list | None]:
    """Read back what :func:`write_study` wrote in ``out``: ``(study, pareto_rows)``, the
    study in :func:`compare`'s form (``pareto_rows`` None if pareto.json is absent)."""
    from ..engine.scenarios import Scenario

    out = Path(out)
    doc = json.loads((out / "tuned.json").read_text())
    tuned = Scenario.from_dict(json.loads((out / "tuned_scenario.json").read_text()))
    study = {"gradient": _result_from_doc(doc, tuned), "cma": None, "hybrid": None,
             "timing": doc["timing"],
             "equal_budget": doc["equal_budget"],
             "heldout": json.loads((out / "heldout.json").read_text())}
    if (out / "tuned_cma.json").exists():
        study["cma"] = _result_from_doc(json.loads((out / "tuned_cma.json").read_text()), tuned)
    if (out / "tuned_hybrid.json").exists():
        study["hybrid"] = _result_from_doc(json.loads((out / "tuned_hybrid.json").read_text()),
                                           tuned)
    rows = None
    if (out / "pareto.json").exists():
        rows = json.loads((out / "pareto.json").read_text())
    return study, rows


# --------------------------------------------------------------------------- replicated study


def random_starts(objective: RobustObjective, seeds, spread: float) -> dict:
    """``{path: (R, ...)}`` starting log-gains, one per seed: seed 0 is the initial gains, any
    other seed s a draw theta0 + spread N(0, I) (key s), projected into the bounds."""
    theta0 = objective.theta0()
    starts = []
    for s in seeds:
        if int(s) == 0:
            starts.append(theta0)
            continue
        keys = jax.random.split(jax.random.PRNGKey(int(s)), len(theta0))
        starts.append({p: v + spread * jax.random.normal(k, v.shape, v.dtype)
                       for k, (p, v) in zip(keys, theta0.items(), strict=True)})
    stacked = jax.tree_util.tree_map(lambda *xs: jax.numpy.stack(xs), *starts)
    return objective.clip(stacked)


def _stack_draws(draws: list, repeat: int) -> dict:
    """``{path: (D repeat, B)}``: each training draw repeated ``repeat`` times (draw-major)."""
    return {p: np.repeat(np.stack([np.asarray(d[p], float) for d in draws]), repeat, axis=0)
            for p in draws[0]}


def batched_backward_cost(objective: RobustObjective, gradient: list, trains: dict,
                          repeats: int = 2) -> dict:
    """The price of a backward step in forward steps at the batch the runs really used: the
    measured time of one batched value_and_grad of the R ``gradient`` runs (their wall time over
    their evaluations) over that of one batched forward evaluation at the same R x B."""
    n_runs = len(gradient)
    theta = {p: jax.numpy.stack([np.log(r.params[p][-1]) for r in gradient])
             for p in gradient[0].params}
    caps = None if objective.effort_limit is None else jax.jit(objective.effort_caps)(trains)
    t0 = time.perf_counter()
    forward = jax.jit(jax.vmap(objective.cost)).lower(theta, trains, caps).compile()
    compile_s = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(forward(theta, trains, caps))
        best = min(best, time.perf_counter() - t0)
    per_gradient = gradient[0].seconds * n_runs / len(gradient[0].cost)
    return {"forward_s": best, "gradient_s": per_gradient, "forward_compile_s": compile_s,
            "gradient_compile_s": gradient[0].compile_seconds, "runs": n_runs,
            "backward_cost": max(per_gradient / best - 1.0, 0.0)}


def hybrid_runs(objective: RobustObjective, *, budget: float, backward_cost: float,
                gradient_fraction: float = 1 / 3, gradient_steps: int | None = None,
                learning_rates=(0.1,), starts: dict | None = None, trains: dict | None = None,
                reject: float | None = None, sigma: float = 0.3, population: int | None = None,
                seeds=(0,), progress=None) -> list[TuneResult]:
    """Gradient first, then CMA-ES: R runs of :func:`~jaxbiman.studies.tuning.descend_runs` on the
    first ``gradient_fraction`` of ``budget`` (forward-step equivalents, a backward step priced
    ``backward_cost``), then :func:`~jaxbiman.studies.cmaes.tune_cma_runs` started at each run's
    best iterate with step ``sigma``, for the whole generations that fit in the rest.

    ``gradient_steps`` (default: what the fraction buys) fixes the gradient's updates; the
    other arguments are those of the two methods, run r using ``learning_rates[r]``,
    ``starts``, ``trains`` and ``seeds[r]``. Returns one :class:`TuneResult` per run whose
    history is the gradient's iterates followed by CMA-ES's best so far, with budgets
    cumulative over both (method "adam+cma-es"; the CMA-ES phase re-evaluates its start
    once, counted); ``trace`` holds ``phase`` (0 gradient, 1 CMA-ES) and CMA-ES's ``sigma``
    (0 in the gradient phase)."""
    from .cmaes import default_population, generations_for_budget, tune_cma_runs

    if not 0.0 < gradient_fraction < 1.0:
        raise ValueError(f"hybrid_runs: gradient_fraction = {gradient_fraction!r} is out of "
                         f"range: allowed (0, 1)")
    rates = np.atleast_1d(np.asarray(learning_rates, float))
    per_update = objective.steps_per_evaluation * (1.0 + backward_cost)
    steps = gradient_steps or max(1, int(gradient_fraction * budget // per_update) - 1)
    gradient = descend_runs(objective, steps=steps, learning_rates=rates, starts=starts,
                            trains=trains, reject=reject, progress=progress)
    spent = float(gradient[0].budget(backward_cost)[-1])
    dims = sum(np.size(v) for v in objective.theta0().values())
    population = population or default_population(dims)
    left = budget - spent
    if left < objective.steps_per_evaluation * (1 + population):
        raise ValueError(f"hybrid_runs: a budget of {budget:.4g} steps leaves {left:.4g} after "
                         f"the gradient's {steps} update(s), less than one CMA-ES generation "
                         f"({objective.steps_per_evaluation * (1 + population):.4g}); raise "
                         f"the budget or lower gradient_fraction")
    generations = generations_for_budget(objective, left, population)
    best = [int(np.argmin(g.cost)) for g in gradient]
    cma_starts = {p: np.stack([np.log(g.params[p][k]) for g, k in zip(gradient, best,
                                                                         strict=True)])
                  for p in gradient[0].params}
    if progress:
        progress(f"then CMA-ES from each run's best iterate: {generations} generations of "
                 f"{population} (sigma {sigma:g})")
    cma = tune_cma_runs(objective, generations=generations, population=population,
                        sigmas=[sigma] * len(rates), seeds=seeds, trains=trains,
                        starts=cma_starts, progress=progress)
    out = []
    for g, c in zip(gradient, cma, strict=True):
        forward = np.concatenate([g.forward_steps, g.forward_steps[-1] + c.forward_steps])
        backward = np.concatenate([g.backward_steps,
                                   g.backward_steps[-1] + np.zeros_like(c.forward_steps)])
        out.append(TuneResult(c.scenario, np.concatenate([g.cost, c.cost]),
                              {p: np.concatenate([g.params[p], c.params[p]]) for p in g.params},
                              g.seconds + c.seconds, g.compile_seconds + c.compile_seconds,
                              forward_steps=forward, backward_steps=backward,
                              method="adam+cma-es",
                              trace={"phase": np.repeat([0, 1], [len(g.cost), len(c.cost)]),
                                     "sigma": np.concatenate([np.zeros(len(g.cost)),
                                                              c.trace["sigma"]])},
                              engine=g.engine))
    return out


def replicate(objective: RobustObjective, draws: list, heldout: dict, *, seeds=(0, 1, 2),
              steps: int = 30, learning_rate: float = 0.1, sigma: float = 0.3,
              population: int | None = None, start_spread: float = 0.3,
              backward_cost: float | None = None, cma_budget_factor: float = 1.0,
              heldout_engine: str = "fast", reject: float | None = None, cma: bool = True,
              hybrid: dict | None = None, fractions=(1.0,), gradient: bool = True,
              linesearches: dict | None = None, progress=None) -> dict:
    """Gradient descent and CMA-ES on every training draw x seed, at an equal budget, all runs
    of a method batched into one compiled call; each tuned gain set judged on ``heldout``.

    Args:
        objective: the training cost; its own conditions are not used, ``draws`` replace them.
        draws: training draws, each ``{path: (B,) values}`` on the objective's condition paths.
        heldout: ``{group: {path: (N,) values}}`` held-out sets, each checked disjoint from
            every draw.
        seeds: per draw, one run of each method per seed: CMA-ES samples with it; gradient
            descent starts from :func:`random_starts` (seed 0: the initial gains).
        steps, learning_rate: the gradient's updates and peak step (its budget sets CMA-ES's).
        sigma, population: CMA-ES's initial step and population (default Hansen's).
        start_spread: spread of the gradient's random starts (log space).
        backward_cost: the price of a backward step in forward steps; default: measured on
            these runs (:func:`batched_backward_cost`).
        cma_budget_factor: CMA-ES's budget as a multiple of the gradient's.
        reject: the gradient's step rejection (:func:`~jaxbiman.studies.tuning.descend_runs`).
        cma: False runs gradient descent alone (e.g. a variant, beside an earlier study's
            CMA-ES runs on the same draws, seeds and ``backward_cost``).
        hybrid: also run :func:`hybrid_runs` at the same budget, with these keyword
            arguments (e.g. ``{"gradient_fraction": 1/3, "sigma": 0.3}``; its gradient phase
            uses ``learning_rate``, the same starts and ``reject``).
        gradient: False skips the plain gradient descent (then ``backward_cost`` must be
            given, and the budget is what its ``steps`` updates would have cost).
        linesearches: also run these line searches of
            :func:`~jaxbiman.studies.tuning.descend_runs` (``{kind: maximum step}``, e.g.
            ``{"backtracking": 0.3, "lbfgs": 1.0}``), ``steps`` updates each from the same
            starts, judged within the same budget.
        fractions: budgets each run is judged at, as fractions of the full one: a run's
            result at f is its best gain set within f x the budget (method label
            ``"{method}@{f:g}"`` for f < 1).

    Returns ``{"runs": [one dict per run: method, draw, seed, train_cost, budget, seconds,
    gains, heldout {group: heldout_row}], "paper": {group: heldout_row}, "settings": ...,
    "results": {method: [TuneResult]}}``.
    """
    from .cmaes import default_population, generations_for_budget, tune_cma_runs

    say = progress or (lambda _: None)
    for d in draws:
        for conditions in heldout.values():
            check_disjoint(objective.base, d, conditions)
    seeds = [int(s) for s in seeds]
    trains = _stack_draws(draws, len(seeds))
    run_seeds = np.tile(seeds, len(draws))
    n_runs = len(run_seeds)
    starts = random_starts(objective, run_seeds, start_spread)
    methods = {}
    if gradient:
        say(f"gradient descent: {n_runs} runs ({len(draws)} draws x {len(seeds)} seeds), "
            f"{steps} updates, peak step {learning_rate:g}")
        methods["gradient"] = descend_runs(
            objective, steps=steps, learning_rates=[learning_rate] * n_runs, starts=starts,
            trains=trains, reject=reject, progress=progress)
    elif backward_cost is None:
        raise ValueError("replicate: without the gradient runs, give backward_cost")
    timing = {"backward_cost": float(backward_cost)} if backward_cost is not None else \
        batched_backward_cost(objective, methods["gradient"], trains)
    backward_cost = timing["backward_cost"]
    say(f"a backward step costs {backward_cost:.2f} forward steps")
    budget = float(objective.steps_per_evaluation * (steps + 1) * (1.0 + backward_cost))
    dims = sum(np.size(v) for v in objective.theta0().values())
    population = population or default_population(dims)
    generations = generations_for_budget(objective, cma_budget_factor * budget, population)
    for kind, rate in (linesearches or {}).items():
        say(f"gradient descent with the {kind} line search: {n_runs} runs, {steps} updates, "
            f"steps up to {rate:g}")
        methods[kind] = descend_runs(objective, steps=steps, learning_rates=[rate] * n_runs,
                                     starts=starts, trains=trains, linesearch=kind,
                                     budget=budget, backward_cost=backward_cost,
                                     progress=progress)
    if hybrid is not None:
        say(f"gradient then CMA-ES: {n_runs} runs, {hybrid}")
        methods["hybrid"] = hybrid_runs(
            objective, budget=budget, backward_cost=backward_cost,
            learning_rates=[learning_rate] * n_runs, starts=starts, trains=trains,
            reject=reject, seeds=run_seeds, population=population, progress=progress,
            **hybrid)
    if cma:
        say(f"CMA-ES: {n_runs} runs, {generations} generations of {population} (sigma "
            f"{sigma:g}), {cma_budget_factor:g} x the gradient's budget of {budget:.3g} steps")
        methods["cma-es"] = tune_cma_runs(objective, generations=generations,
                                          population=population, sigmas=[sigma] * n_runs,
                                          seeds=run_seeds, trains=trains, progress=progress)
    runs, scenarios = [], {"paper gains": objective.base}
    for (kind, results), fraction in ((m, f) for m in methods.items() for f in fractions):
        method = kind if fraction == 1.0 else f"{kind}@{fraction:g}"
        for r, res in enumerate(results):
            last = np.flatnonzero(res.budget(backward_cost) <= fraction * budget * (1 + 1e-9))
            if last.size == 0:
                continue
            last = int(last[-1])
            k = int(np.argmin(res.cost[: last + 1]))  # the best gain set within the budget
            label = f"{method} draw {r // len(seeds)} seed {run_seeds[r]}"
            gains = {p: v[k].tolist() for p, v in res.params.items()}
            scenarios[label] = objective.base.with_gains(gains)
            runs.append({"method": method, "draw": r // len(seeds), "seed": int(run_seeds[r]),
                         "kind": kind, "fraction": float(fraction),
                         "label": label, "train_cost": float(res.cost[k]),
                         "initial_cost": float(res.cost[0]),
                         "best_at": k, "final_cost": float(res.cost[last]),
                         "budget": float(res.budget(backward_cost)[last]),
                         "forward_steps": float(res.forward_steps[last]),
                         "backward_steps": float(res.backward_steps[last]),
                         "seconds": res.seconds * last / max(len(res.cost) - 1, 1),
                         "compile_seconds": res.compile_seconds, "engine": res.engine,
                         "gains": gains, "cost_history": res.cost.tolist(),
                         "budget_history": res.budget(backward_cost).tolist(),
                         **({"sigma_history": res.trace["sigma"].tolist()}
                            if "sigma" in res.trace else {})})
    tables = {}
    for group, conditions in heldout.items():
        say(f"held-out set {group!r}: {len(scenarios)} gain sets x "
            f"{len(next(iter(conditions.values())))} conditions")
        tables[group] = heldout_table(scenarios, conditions, engine=heldout_engine)
    for run in runs:
        run["heldout"] = {g: t[run["label"]] for g, t in tables.items()}
    return {"runs": runs, "paper": {g: t["paper gains"] for g, t in tables.items()},
            "settings": {"steps": steps, "learning_rate": learning_rate, "sigma": sigma,
                         "population": population, "generations": generations,
                         "start_spread": start_spread, "backward_cost": backward_cost,
                         "budget": budget, "cma_budget_factor": cma_budget_factor,
                         "draws": len(draws), "seeds": seeds, "reject": reject,
                         "hybrid": hybrid, "fractions": list(fractions),
                         "linesearches": linesearches,
                         "effort_limit": objective.effort_limit,
                         "effort_weight": objective.effort_weight,
                         "conditions": objective.conditions,
                         "n_steps": objective.base.n_steps, "paths": list(objective.paths),
                         "timing": timing},
            "results": methods}


def step_sizes(objective: RobustObjective, draw: dict, *, learning_rates, sigmas=(),
               seeds=(0, 1, 2), steps: int = 30, population: int | None = None,
               backward_cost: float | None = None, reject: float | None = None,
               progress=None) -> dict:
    """Each method's step size chosen on the training set alone: gradient descent from the
    initial gains at each of ``learning_rates``, CMA-ES at each of ``sigmas`` x ``seeds``, on
    one training ``draw``, at the gradient's budget. Returns ``{"gradient": {lr: best training
    cost}, "cma-es": {sigma: [best cost per seed]}, "best_learning_rate", "best_sigma",
    "gradient_history": {lr: every iterate's cost}}``
    (CMA-ES's best by the mean over seeds). Its runs are not counted in the study's budgets."""
    from .cmaes import default_population, generations_for_budget, tune_cma_runs

    trains1 = _stack_draws([draw], len(learning_rates))
    gradient = descend_runs(objective, steps=steps, learning_rates=list(learning_rates),
                            trains=trains1, reject=reject, progress=progress)
    timing = {"backward_cost": float(backward_cost)} if backward_cost is not None else \
        batched_backward_cost(objective, gradient, {p: jax.numpy.asarray(v)
                                                    for p, v in trains1.items()})
    budget = float(gradient[0].budget(timing["backward_cost"])[-1])
    dims = sum(np.size(v) for v in objective.theta0().values())
    population = population or default_population(dims)
    generations = generations_for_budget(objective, budget, population)
    run_sigmas = np.repeat(np.asarray(sigmas, float), len(seeds))
    cma = tune_cma_runs(objective, generations=generations, population=population,
                        sigmas=run_sigmas, seeds=np.tile(seeds, len(sigmas)),
                        trains=_stack_draws([draw], len(run_sigmas)),
                        progress=progress) if len(sigmas) else []
    by_lr = {float(lr): float(np.min(res.cost))  # each method's best gain set, as in replicate
             for lr, res in zip(learning_rates, gradient, strict=True)}
    by_sigma = {float(sg): [float(np.min(res.cost)) for res in cma[i * len(seeds):
                                                                (i + 1) * len(seeds)]]
                for i, sg in enumerate(sigmas)}
    return {"gradient": by_lr, "cma-es": by_sigma, "budget": budget, "timing": timing,
            "gradient_history": {float(lr): res.cost.tolist()
                                 for lr, res in zip(learning_rates, gradient, strict=True)},
            "generations": generations, "population": population,
            "best_learning_rate": min(by_lr, key=by_lr.get), "reject": reject,
            "best_sigma": min(by_sigma, key=lambda k: np.mean(by_sigma[k])) if by_sigma else None,
            "sigma_trace": {float(sg): [np.asarray(res.trace["sigma"]).tolist()
                                        for res in cma[i * len(seeds):(i + 1) * len(seeds)]]
                            for i, sg in enumerate(sigmas)}}


def _spread(values) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    v = np.asarray(values, float)
    return f"{v.mean():.3g} ± {v.std(ddof=1) if v.size > 1 else 0.0:.2g}"


def aggregate(study: dict) -> dict:
    """Per method, mean and sample standard deviation over its runs of the training cost, the
    budget, and each held-out group's success rate, mean / worst pose and position error (mm)
    and mean effort: ``{method: {column: (mean, std, n)}}`` with columns ``train_cost``,
    ``budget``, ``seconds`` and ``{group}/{heldout column}``."""
    out = {}
    for method in dict.fromkeys(r["method"] for r in study["runs"]):
        runs = [r for r in study["runs"] if r["method"] == method]
        cols = {"train_cost": [r["train_cost"] for r in runs],
                "budget": [r["budget"] for r in runs], "seconds": [r["seconds"] for r in runs]}
        for group in runs[0]["heldout"]:
            for key in ("success_rate", "mean_error_mm", "worst_error_mm", "mean_position_mm",
                        "worst_position_mm", "mean_orientation_mrad", "mean_eps_x",
                        "mean_effort"):
                cols[f"{group}/{key}"] = [r["heldout"][group][key] for r in runs]
        out[method] = {k: (float(np.mean([x for x in v if x is not None]))
                           if any(x is not None for x in v) else None,
                           float(np.std([x for x in v if x is not None], ddof=1))
                           if sum(x is not None for x in v) > 1 else 0.0, len(v))
                       for k, v in cols.items()}
    return out


def format_replicated(study: dict, title: str = "") -> str:
    """A :func:`replicate` result as markdown: the set-up, training cost and budget per method
    (mean ± sample standard deviation over draws x seeds), and per held-out group the paper
    gains against each method's spread; then every run's own row."""
    st = study["settings"]
    runs = study["runs"]

    kinds = {r["method"]: r.get("kind") for r in runs}

    def describe(method, s):
        kind = kinds.get(method) or ("cma-es" if method.lower().startswith("cma") else
                                     "gradient")
        if kind == "cma-es":
            return (f"{method}: {s['generations']} generations of {s['population']}, sigma "
                    f"{s['sigma']:g}, {s['cma_budget_factor']:g} x the gradient's budget")
        rej = (f", an iterate {s['reject']:.0%} above the run's best rejected (back to the best, "
               f"half the step)" if s.get("reject") is not None else "")
        if kind in (s.get("linesearches") or {}):
            search = {"backtracking": "Adam's direction, backtracking (Armijo) line search",
                      "lbfgs": "L-BFGS, zoom (strong Wolfe) line search"}.get(kind, kind)
            return (f"{method}: {s['steps']} updates, {search} with steps up to "
                    f"{s['linesearches'][kind]:g}, its evaluations counted, the gradient's "
                    f"starts")
        if kind == "hybrid":
            h = s["hybrid"]
            share = (f"{h['gradient_steps']} update(s)" if h.get("gradient_steps") else
                     f"the first {h.get('gradient_fraction', 1 / 3):.2g} of the budget")
            return (f"{method}: gradient descent for {share} (peak step "
                    f"{s['learning_rate']:g}{rej}, the gradient's starts), then CMA-ES from each "
                    f"run's best iterate at sigma {h.get('sigma', 0.3):g} for the rest")
        return (f"{method}: {s['steps']} updates, peak step {s['learning_rate']:g}{rej}, "
                f"starting at the paper gains (seed 0) or {s['start_spread']:g}-spread random "
                f"starts")

    parts = st.get("parts") or {m: st for m in dict.fromkeys(r["method"] for r in runs)}
    whole = {r["method"] for r in runs if r.get("fraction", 1.0) == 1.0}
    parts = {m: s for m, s in parts.items() if m in whole}
    effort = (f"Effort capped at {st['effort_limit']:g} x the paper gains' on each training "
              f"condition (a barrier; effort weight {st.get('effort_weight', 0):g}). "
              if st.get("effort_limit") else "")
    shares = [f for f in st.get("fractions", [1.0]) if f < 1.0]
    shares = (f" Each method is also judged at {', '.join(f'{f:.2g}' for f in shares)} of the "
              f"budget: its best gain set within that share." if shares else "")
    lines = [f"## {title}" if title else "", "",
             f"Tuned: {', '.join(st['paths'])}; {st['draws']} training draws x seeds "
             f"{st['seeds']} per method, {st['conditions']} conditions x {st['n_steps']} steps "
             f"each. {effort}" + "; ".join(describe(m, s) for m, s in parts.items())
             + f". A backward step counts as {st['backward_cost']:.2f} forward steps. Each "
             "run's result is its best gain set within the budget (CMA-ES: best candidate; "
             f"gradient: best iterate).{shares} Mean ± sample standard deviation over the runs.",
             "",
             "| method | runs | budget (forward-step equivalents) | forward steps | backward "
             "steps | training cost | wall time per run (s; its share of the batched call) | "
             "compile (s, once for all runs) | engine |",
             "|---|---|---|---|---|---|---|---|---|"]
    start = {r["draw"]: r["initial_cost"] for r in runs if r["seed"] == 0}  # per draw
    lines.append(f"| paper gains | - | - | - | - | {_spread(list(start.values()))} | - | - | - |")
    for method in dict.fromkeys(r["method"] for r in runs):
        rs = [r for r in runs if r["method"] == method]
        lines.append(f"| {method} | {len(rs)} | {_spread([r['budget'] for r in rs])} | "
                     f"{rs[0]['forward_steps']:.3g} | {rs[0]['backward_steps']:.3g} | "
                     f"{_spread([r['train_cost'] for r in rs])} | "
                     f"{_spread([r['seconds'] for r in rs])} | "
                     f"{_f(rs[0].get('compile_seconds'), '.0f')} | {rs[0].get('engine') or '-'} |")
    for group, paper in study["paper"].items():
        lines += ["", f"**Held out: {group}** ({paper['conditions']} conditions; errors and "
                  "effort over the completed runs, then mean ± std over the tuning runs)", "",
                  "| gains | success | mean RMS pose error (mm) | worst (mm) | mean RMS position "
                  "error (mm) | worst (mm) | mean RMS ‖ε_x‖ (own κ) | mean effort (N² m² s) |",
                  "|---|---|---|---|---|---|---|---|",
                  f"| paper gains | {paper['success_rate']:.0%} | "
                  f"{_f(paper['mean_error_mm'], '.3f')} | {_f(paper['worst_error_mm'], '.3f')} | "
                  f"{_f(paper['mean_position_mm'], '.3f')} | "
                  f"{_f(paper['worst_position_mm'], '.3f')} | {_f(paper['mean_eps_x'], '.4f')} | "
                  f"{_f(paper['mean_effort'], '.4g')} |"]
        for method in dict.fromkeys(r["method"] for r in runs):
            rows = [r["heldout"][group] for r in runs if r["method"] == method]
            cell = lambda k, rows=rows: _spread([row[k] for row in rows])  # noqa: E731
            rates = [r["success_rate"] for r in rows]
            lines.append(f"| {method} | {np.mean(rates):.0%} (worst run {min(rates):.0%}) | "
                         f"{cell('mean_error_mm')} | {cell('worst_error_mm')} | "
                         f"{cell('mean_position_mm')} | {cell('worst_position_mm')} | "
                         f"{cell('mean_eps_x')} | {cell('mean_effort')} |")
    bounds = all("on_bounds" in r for r in runs)
    n_gains = sum(np.size(v) for v in runs[0]["gains"].values())
    lines += ["", "Every run (training cost of its best gain set within the budget; held-out "
              "mean / worst pose error in mm" + (f"; how many of the {n_gains} tuned gains sit "
                                                  "on the box bounds" if bounds else "") + "):",
              "", "| run | training cost | " + " | ".join(study["paper"])
              + (" | on the bounds |" if bounds else " |"),
              "|---|---|" + "---|" * (len(study["paper"]) + bounds)]
    for r in runs:
        cells = " | ".join(f"{_f(h['mean_error_mm'], '.3f')} / {_f(h['worst_error_mm'], '.3f')}"
                           for h in r["heldout"].values())
        extra = f" | {r['on_bounds']}" if bounds else ""
        lines.append(f"| {r['label']} | {r['train_cost']:.4f} | {cells}{extra} |")
    return "\n".join(lines) + "\n"


def descent_line(objective: RobustObjective, theta: dict | None = None):
    """The line of steepest descent through ``theta`` (default the initial gains): returns
    the cost there, the gradient's norm ||g|| and ``along(ts)``, the log-gains
    ``theta + t d`` for each t in ``ts`` stacked on a leading axis, d = -g / ||g|| the unit
    descent direction (t in log-units)."""
    theta = objective.theta0() if theta is None else theta
    value, grad = jax.jit(jax.value_and_grad(objective))(theta)
    flat_g, unravel = jax.flatten_util.ravel_pytree(grad)
    norm = float(np.linalg.norm(np.asarray(flat_g)))
    d = -np.asarray(flat_g) / norm
    flat0 = np.asarray(jax.flatten_util.ravel_pytree(theta)[0])

    def along(ts):
        ts = np.asarray(ts, float)
        return jax.vmap(unravel)(jax.numpy.asarray(flat0[None] + ts[:, None] * d[None]))

    return float(value), norm, along


def gradient_check(objective: RobustObjective, theta: dict | None = None, *,
                   steps=(1e-1, 1e-2, 1e-3, 1e-4), profile=None) -> dict:
    """The gradient's quality over the objective's whole horizon: along the unit descent
    direction d = -g / ||g|| at ``theta`` (default the initial gains), the autodiff slope g.d
    against central differences (f(theta + h d) - f(theta - h d)) / 2h for each h in ``steps``,
    and the cost profile f(theta + t d) for t in ``profile`` (log-space distances, default 21
    points on [-1, 1]; a rough
    landscape shows as a profile whose local slopes disagree with g.d). All points are one
    batched evaluation. Returns ``{"slope_ad", "slope_fd": {h: ...}, "profile_t",
    "profile_cost", "gradient_norm"}``."""
    profile = np.linspace(-1.0, 1.0, 21) if profile is None else profile
    value, norm, along = descent_line(objective, theta)
    steps = np.asarray(steps, float)
    ts = np.concatenate([steps, -steps, np.asarray(profile, float)])
    costs = np.asarray(jax.jit(objective.population)(along(ts)))
    n = len(steps)
    fd = (costs[:n] - costs[n:2 * n]) / (2 * steps)
    return {"cost": float(value), "gradient_norm": norm, "slope_ad": -norm,
            "slope_fd": {float(h): float(s) for h, s in zip(steps, fd, strict=True)},
            "profile_t": ts[2 * n:].tolist(), "profile_cost": costs[2 * n:].tolist()}


def fraction_labels(labels: dict, fractions) -> dict:
    """``labels`` ({method: label}, e.g. ``{"gradient": "Adam"}``) extended to the methods a
    :func:`replicate` with ``fractions`` names: ``"{method}@{f:g}"`` -> ``"{label} at {f:.2g}
    of the budget"`` for each f < 1; for :func:`merge_studies`."""
    out = dict(labels)
    for f in fractions:
        if f < 1.0:
            out.update({f"{m}@{f:g}": f"{label} at {f:.2g} of the budget"
                        for m, label in labels.items()})
    return out


def descent_conditions(objective: RobustObjective, theta: dict | None = None,
                       ts=(0.0, 0.4, 0.45, 0.5, 0.6, 0.8)) -> dict:
    """What each training condition does along the unit descent direction d = -g / ||g|| at
    ``theta`` (default the initial gains): at each t in ``ts`` (log-units), per condition the
    failure code, the effort rate (N^2 m^2 / s), the RMS pose error (mm, mean over the hands),
    the failure margin and the largest joint speed (rad/s), and the batch cost. Returns
    ``{"t": [...], "cost": [...], field: [[per condition] per t]}``."""
    from .tuning import effort_rate

    _, _, along = descent_line(objective, theta)
    summaries, cost = jax.jit(objective.summaries), jax.jit(objective)
    out = {"t": [float(t) for t in ts], "cost": [], "failure": [], "effort_rate": [],
           "pose_error_mm": [], "failure_margin": [], "max_joint_speed": []}
    for t in ts:
        th = jax.tree_util.tree_map(lambda x: x[0], along([t]))
        s = summaries(th)
        out["cost"].append(float(cost(th)))
        out["failure"].append(np.asarray(s.failure).tolist())
        out["effort_rate"].append(np.asarray(jax.vmap(effort_rate)(s)).tolist())
        out["pose_error_mm"].append((np.asarray(s.rms_pose_error_m).mean(-1) * 1e3).tolist())
        out["failure_margin"].append(np.asarray(s.failure_margin).tolist())
        out["max_joint_speed"].append(np.asarray(s.max_joint_speed).tolist())
    return out


def merge_studies(parts: list) -> dict:
    """One :func:`replicate` document from several on the same draws, seeds, held-out sets and
    budget (e.g. a gradient variant run beside an earlier study's CMA-ES): ``parts`` is a list
    of ``(study, {method: new label})`` (methods left out of the map keep their name). The
    first study's ``paper`` rows and settings are kept, every part's own settings under
    ``settings["parts"]``, by their new labels."""
    runs, own = [], {}
    for study, rename in parts:
        for r in study["runs"]:
            method = rename.get(r["method"], r["method"])
            own[method] = study["settings"]
            runs.append({**r, "method": method,
                         "label": r["label"].replace(r["method"], method, 1)})
    first = parts[0][0]
    return {"runs": runs, "paper": first["paper"], "settings": {**first["settings"],
                                                                "parts": own}}
