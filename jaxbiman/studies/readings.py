"""Readings of the paper's ambiguities: the four studies under each, and which claims hold where.

A :class:`Reading` is one way to read an ambiguous passage (``../PAPER_NOTES``), written as a
change to a paper scenario. :func:`run_readings` evaluates the four paper scenarios under each
reading in :data:`READINGS` (one at a time, and the task-space margin, the reading that changes
the most, combined with each other one) and tabulates claims (i)-(iv) with their figures
(:func:`jaxbiman.studies.reproduce.claims`). ``jaxbiman reproduce --readings`` writes the matrix as
``readings.md`` and ``readings.json``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path

import jax

from ..arms.puma560 import puma560
from ..engine.scenarios import PAPER_SCENARIOS, Scenario, paper_scenario
from ..engine.simulate import evaluate
from ..models import metrics
from .reproduce import claims

__all__ = ["Reading", "READINGS", "COMBINED_WITH", "reading_scenario", "run_readings",
           "format_readings"]


@dataclasses.dataclass(frozen=True)
class Reading:
    """One reading of an ambiguity: ``apply`` turns a paper scenario into that reading.

    Attributes:
        name: short id (``'task_margin'``).
        text: what the reading says, with the equation.
        note: the PAPER_NOTES row it resolves.
        apply: ``Scenario -> Scenario``.
        law_form: ``'per_step'`` or ``'continuous'``: the gains of eq. (27) are per step or per
            second, so this one is chosen when the scenario is built, not applied after.
    """

    name: str
    text: str
    note: int
    apply: Callable[[Scenario], Scenario] = lambda sc: sc
    law_form: str = "per_step"


def _laws(product: str):
    def apply(sc):
        c = sc.controller
        return sc.replace(controller=dataclasses.replace(
            c, task=dataclasses.replace(c.task, product=product),
            joint=dataclasses.replace(c.joint, product=product)))
    return apply


#: the readings that change outcomes; the first is jaxbiman's default.
READINGS = (
    Reading("default", "jaxbiman's defaults (README, Modelling decisions)", 0),
    Reading("task_margin", "margin L on the task error: J^T L eps_x, eq. (14)", 10,
            lambda sc: sc.replace(controller__margin_space="task")),
    Reading("elbow_push", "push through the elbow point's Jacobian, eq. (30)", 12,
            lambda sc: sc.replace(push__point="elbow")),
    Reading("diagonal_law", "eq. (20) element-wise: K, D diagonal, driven by eps_i e_i", 7,
            _laws("diagonal")),
    Reading("leader_follower", "eq. (13) from the measured left hand (leader-follower)", 9,
            lambda sc: sc.replace(controller__right_reference="measured")),
    Reading("continuous_law", "the law as a rate, Q per second, eqs. (17), (20)", 6,
            law_form="continuous"),
    Reading("friction", "the toolbox's joint friction on, eq. (6)", 14,
            lambda sc: sc.replace(arm=puma560(friction=True))),
    Reading("move_and_hold", "eq. (7) as a move to T/2 and a hold", 1,
            lambda sc: sc.replace(trajectory__profile="move_and_hold")),
)

#: the reading combined with every other one in the matrix.
COMBINED_WITH = "task_margin"


def _by_name() -> dict:
    return {r.name: r for r in READINGS}


def reading_scenario(name: str, readings, **overrides) -> Scenario:
    """Paper scenario ``name`` under the given readings (names or :class:`Reading`)."""
    table = _by_name()
    chosen = [table[r] if isinstance(r, str) else r for r in readings]
    forms = {r.law_form for r in chosen} - {"per_step"}
    sc = paper_scenario(name, law_form=forms.pop() if forms else "per_step", **overrides)
    for r in chosen:
        sc = r.apply(sc)
    return sc


def _rows(combine: bool):
    singles = [(r.name,) for r in READINGS]
    if not combine:
        return singles
    pairs = [(COMBINED_WITH, r.name) for r in READINGS if r.name not in ("default", COMBINED_WITH)]
    return singles + pairs


def run_readings(out: str | Path | None = "out/reproduce", *, combine: bool = True,
                 rows=None, progress=print, **overrides) -> dict:
    """The readings matrix: the four paper scenarios under each reading, and their claims.

    Args:
        out: folder for ``readings.json`` and ``readings.md`` (None: write nothing).
        combine: also run :data:`COMBINED_WITH` together with each other reading.
        rows: the rows to run instead, as tuples of reading names (``[("default",),
            ("task_margin", "friction")]``).
        progress: callable taking one line per reading, or None.
        overrides: passed to every :func:`~jaxbiman.engine.scenarios.paper_scenario` (e.g. a short
            ``n_steps`` for a quick look; the matrix in the README is on the defaults).

    Returns ``{"rows": [{"readings": [...], "claims": [...], "summaries": {...}}, ...]}``.
    """
    table = _by_name()
    keys = [tuple(r) for r in rows] if rows is not None else _rows(combine)
    for names in keys:
        for n in names:
            if n not in table:
                raise ValueError(f"run_readings: unknown reading {n!r}; choose from "
                                 f"{tuple(table)}")
    rows = []
    for i, names in enumerate(keys, 1):
        t0 = time.perf_counter()
        summaries = {}
        for name in PAPER_SCENARIOS:
            sc = reading_scenario(name, [n for n in names if n != "default"], **overrides)
            summaries[name] = metrics.to_json(jax.device_get(evaluate(sc, engine="reference")))
        rows.append({"readings": list(names), "claims": claims(summaries),
                     "summaries": summaries})
        if progress:
            verdict = " ".join("yes" if c["holds"] else "no" for c in rows[-1]["claims"])
            progress(f"[{i}/{len(keys)}] {' + '.join(names):32s} claims (i)-(iv): {verdict} "
                     f"({time.perf_counter() - t0:.1f} s)")
    doc = {"readings": {r.name: {"text": r.text, "paper_note": r.note} for r in READINGS},
           "rows": rows}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "readings.json").write_text(json.dumps(doc, separators=(",", ":")))
        (out / "readings.md").write_text(format_readings(doc))
    return doc


def _mark(ok: bool) -> str:
    return "**yes**" if ok else "no"


def _failures(f: dict) -> str:
    out = [f"{who} {f[who + '_failure']} at {f[who + '_failure_time_s']:.2f} s"
           for who in ("task", "hybrid") if f[who + "_failure"]]
    return f" ({', '.join(out)})" if out else ""


def format_readings(doc: dict) -> str:
    """The readings matrix as Markdown: rows = readings, columns = claims with their figures."""
    lines = [
        "# The paper's claims under each reading of its ambiguities",
        "",
        "Generated by `jaxbiman reproduce --readings`. Ratios are task space / hybrid (> 1: "
        "hybrid lower); K and D ratios are x-y-z means over both arms (per axis in "
        "readings.json).",
        "",
        "| reading | (i) no adaptation fails, task space completes | (ii) hybrid tracks better "
        "(RMS ratio) | (iii) hybrid K, D lower (peak K, peak D; time-mean K, D) | more than "
        "10x | (iv) less effort (total; adaptive) |",
        "|---|---|---|---|---|---|",
    ]
    for row in doc["rows"]:
        c1, c2, c3, c4 = row["claims"]
        f1, f2, f3, f4 = (c["figures"] for c in row["claims"])
        when = (f"{f1['no_adaptation_failure']} at {f1['no_adaptation_failure_time_s']:.2f} s"
                if f1["no_adaptation_failure_time_s"] is not None else "completes")
        lines.append(
            f"| {' + '.join(row['readings'])} "
            f"| {_mark(c1['holds'])}: {when}; task space "
            f"{'completes' if f1['task_space_completed'] else 'fails'} "
            f"| {_mark(c2['holds'])}: {f2['rms_ratio']:.2f}x{_failures(f2)} "
            f"| {_mark(c3['holds'])}: {f3['peak_K']:.1f}x, {f3['peak_D']:.1f}x; "
            f"{f3['mean_K']:.1f}x, {f3['mean_D']:.1f}x "
            f"| {_mark(c3['ten_times'])} "
            f"| {_mark(c4['holds'])}: {f4['effort_ratio']:.2f}x; "
            f"{f4['adaptive_effort_ratio']:.2f}x |")
    lines += ["", "Readings:", ""]
    for name, r in doc["readings"].items():
        lines.append(f"* `{name}`: {r['text']}"
                     + (f" (PAPER_NOTES {r['paper_note']})" if r["paper_note"] else ""))
    return "\n".join(lines) + "\n"
