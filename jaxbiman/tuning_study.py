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
import numpy as np

from .scenarios import get_path
from .tuning import RobustObjective, TuneResult, descend, heldout_table

__all__ = ["check_disjoint", "measure_backward_cost", "compare", "pareto", "format_heldout",
           "format_summary", "write_study", "result_doc", "load_study"]


def check_disjoint(base, train: dict, heldout: dict) -> None:
    """Raise ``ValueError`` if a held-out condition equals a training condition (compared on
    the union of their paths, a path a set leaves out taking the base scenario's value)."""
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
            population: int = 16, sigma: float = 0.3, seed: int = 0,
            backward_cost: float | None = None, heldout_engine: str = "reference",
            cma_engine: str | None = None, progress=None) -> dict:
    """Tune ``objective`` by gradient descent (``steps`` updates) and, with ``cma``, by CMA-ES
    on ``cma_budget_factor`` times the gradient's budget; compare the paper's (initial),
    gradient-tuned and CMA-tuned gains on ``heldout`` (``{group: {path: (N,) values}}``, or
    one ``{path: values}`` set).

    Returns a dict: ``gradient`` and ``cma`` (:class:`~jaxbiman.tuning.TuneResult` or None),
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
    gradient = descend(objective, steps=steps, learning_rate=learning_rate, progress=progress)
    budget = float(gradient.budget(r)[-1])
    cma_result, within = None, None
    if cma:
        from .cmaes import generations_for_budget, tune_cma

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
    if cma_result is not None:
        scenarios["CMA-ES at the equal budget"] = at_budget
        if k < len(cma_result.cost) - 1:
            scenarios[f"CMA-ES, {cma_budget_factor:g} x budget"] = cma_result.scenario
    tables = {}
    for group, conditions in groups.items():
        say(f"held-out set {group!r}: {len(next(iter(conditions.values())))} conditions")
        tables[group] = heldout_table(scenarios, conditions, engine=heldout_engine)
    return {"gradient": gradient, "cma": cma_result, "timing": timing,
            "equal_budget": {"forward_steps": budget, "gradient_cost": float(gradient.cost[-1]),
                             "cma_cost": within},
            "heldout": tables}


def pareto(objective: RobustObjective, weights, *, steps: int = 15,
           learning_rate: float = 0.05, conditions: dict | None = None,
           progress=None) -> list[dict]:
    """Tune at each effort weight in ``weights`` (a fresh descent from the base gains each)
    and report the error-effort trade-off on ``conditions`` (default: the training set):
    per weight the :func:`~jaxbiman.tuning.heldout_table` row (success rate, mean and worst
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


def format_heldout(tables: dict) -> str:
    """The held-out tables (``compare(...)["heldout"]``) as markdown."""
    lines = []
    for group, table in tables.items():
        n = next(iter(table.values()))["conditions"]
        lines += [f"**{group}** ({n} conditions; RMS and effort over the completed runs)", "",
                  "| gains | success | mean RMS ‖ε_x‖ | worst RMS ‖ε_x‖ | mean effort "
                  "(N² m² s) |", "|---|---|---|---|---|"]
        for label, row in table.items():
            def f(x, fmt):
                return "-" if x is None else format(x, fmt)
            lines.append(f"| {label} | {row['success_rate']:.0%} | {f(row['mean_rms'], '.4f')} "
                         f"| {f(row['worst_rms'], '.4f')} | {f(row['mean_effort'], '.4g')} |")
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
                  "| effort weight | success | mean RMS ‖ε_x‖ | mean effort (N² m² s) |",
                  "|---|---|---|---|"]
        start = pareto_rows[0]["initial"]
        lines.append(f"| paper gains | {start['success_rate']:.0%} | {start['mean_rms']:.4f} | "
                     f"{start['mean_effort']:.4g} |")
        for row in pareto_rows:
            t = row["tuned"]
            rms = "-" if t["mean_rms"] is None else f"{t['mean_rms']:.4f}"
            effort = "-" if t["mean_effort"] is None else f"{t['mean_effort']:.4g}"
            lines.append(f"| {row['effort_weight']:g} | {t['success_rate']:.0%} | {rms} | "
                         f"{effort} |")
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
            "compile_seconds": res.compile_seconds,
            **{k: np.asarray(v).tolist() for k, v in res.trace.items()}}


def write_study(out, study: dict, *, pareto_rows: list | None = None, dpi: int = 90) -> list:
    """Write a :func:`compare` result (and optionally :func:`pareto` rows) to ``out``:
    tuned.json (gradient), tuned_cma.json, tuned_scenario.json, heldout.md, heldout.json,
    cost.png, and pareto.json/pareto.png. Returns the paths written."""
    from . import plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    r = study["timing"]["backward_cost"]
    written = []

    def put(name, text):
        (out / name).write_text(text)
        written.append(out / name)

    put("tuned.json", json.dumps({**result_doc(study["gradient"], r), "timing": study["timing"],
                                  "equal_budget": study["equal_budget"]}, indent=1))
    put("tuned_scenario.json", json.dumps(study["gradient"].scenario.to_dict(), indent=1))
    if study["cma"] is not None:
        put("tuned_cma.json", json.dumps(result_doc(study["cma"], r), indent=1))
    put("heldout.json", json.dumps(study["heldout"], indent=1))
    put("heldout.md", format_heldout(study["heldout"]))
    runs = {"gradient (Adam)": study["gradient"]}
    if study["cma"] is not None:
        runs["CMA-ES (best so far)"] = study["cma"]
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
    trace = {k: np.asarray(doc[k]) for k in ("population_mean", "sigma") if k in doc}
    return TuneResult(scenario.with_gains(doc["gains"]), np.asarray(doc["cost"]),
                      {p: np.asarray(v) for p, v in doc["params"].items()}, doc["seconds"],
                      doc["compile_seconds"], forward_steps=np.asarray(doc["forward_steps"]),
                      backward_steps=np.asarray(doc["backward_steps"]), method=doc["method"],
                      trace=trace)


def load_study(out) -> tuple[dict, list | None]:
    """Read back what :func:`write_study` wrote in ``out``: ``(study, pareto_rows)``, the
    study in :func:`compare`'s form (``pareto_rows`` None if pareto.json is absent)."""
    from .scenarios import Scenario

    out = Path(out)
    doc = json.loads((out / "tuned.json").read_text())
    tuned = Scenario.from_dict(json.loads((out / "tuned_scenario.json").read_text()))
    study = {"gradient": _result_from_doc(doc, tuned), "cma": None, "timing": doc["timing"],
             "equal_budget": doc["equal_budget"],
             "heldout": json.loads((out / "heldout.json").read_text())}
    if (out / "tuned_cma.json").exists():
        study["cma"] = _result_from_doc(json.loads((out / "tuned_cma.json").read_text()), tuned)
    rows = None
    if (out / "pareto.json").exists():
        rows = json.loads((out / "pareto.json").read_text())
    return study, rows
