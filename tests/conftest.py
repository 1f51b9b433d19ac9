"""Test set-up.

- The reference numbers are float64: importing jaxbiman changes no global state, so the tests
  turn it on here, before any computation.
- One persistent compilation cache for the whole run (``JAX_COMPILATION_CACHE_DIR``, a fresh
  temporary folder unless the caller names one), set before JAX starts, so that a pytest
  worker, a subprocess (the CLI, a notebook's kernel) or a test that builds the same program
  again loads what another one compiled.
- The tests' programs compile with LLVM's optimisation off (``TEST_XLA_FLAGS``, added to the
  caller's ``XLA_FLAGS`` before JAX starts): XLA's own passes are unchanged, the values equal
  the default options' to round-off, and compiling, most of the suite's time, is shorter.
- The longest modules run first (``LONGEST_FIRST``; each worker runs whole modules).
- A compile budget: every XLA compile and JAX trace is counted per test and per program, and
  the run ends with the tests and programs that cost the most compile time.
"""

import json
import os
import tempfile
import time
from collections import defaultdict
from pathlib import Path

#: the compile options of the tests' programs: compiling is most of the suite's time, and
#: these shorten it at equal values (benchmarks/test_options.md, tests/README.md)
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:  # the controller's choice reaches the workers
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxbiman-test-cache-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
# LLVM's optimisation off for the tests' programs (XLA's own passes, which decide fusion and
# keep the fusion cuts, are unchanged): set before JAX starts, kept by the workers and the
# notebooks' kernels, and appended to what the caller set
if TEST_XLA_FLAGS not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + TEST_XLA_FLAGS).strip()
# the command line's own cache (jaxbiman.cli.CACHE_DIR, read at import) is the run's, so a CLI
# test shares programs with the rest and writes nothing into the user's home
os.environ["JAXBIMAN_CACHE"] = os.environ["JAX_COMPILATION_CACHE_DIR"]

import jax  # noqa: E402
import pytest  # noqa: E402
from jax import monitoring  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))

# --- the compile budget -------------------------------------------------------------------
_EVENTS = {"/jax/core/compile/backend_compile_duration": "xla",
           "/jax/core/compile/jaxpr_trace_duration": "trace",
           "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower"}
_current = {"test": "(collection)"}
# per test: [XLA compiles, XLA seconds, trace+lower seconds]; per program: [compiles, seconds]
_by_test: dict = defaultdict(lambda: [0, 0.0, 0.0])
_by_program: dict = defaultdict(lambda: [0, 0.0])
# per test: [program name, XLA seconds] of each compile of a second or more
_big: dict = defaultdict(list)
# per test module: seconds of its tests' set-up, call and tear-down (as --durations counts)
_by_module: dict = defaultdict(float)


def _listen(event, duration, **kwargs):
    kind = _EVENTS.get(event)
    if kind is None:
        return
    row = _by_test[_current["test"]]
    if kind == "xla":
        row[0] += 1
        row[1] += duration
        prog = _by_program[kwargs.get("fun_name", "?")]
        prog[0] += 1
        prog[1] += duration
        if duration >= 1.0:
            _big[_current["test"]].append([kwargs.get("fun_name", "?"), round(duration, 1)])
    else:
        row[2] += duration


monitoring.register_event_duration_secs_listener(_listen)


#: the test modules that take longest (docs/ci_runs.md's runs), run first: each worker takes a
#: whole module when it is free (``--dist loadfile``), so the longest ones must not be left to
#: the end, when one worker would run on alone; the rest keep their alphabetical order
LONGEST_FIRST = ("test_tuning", "test_kernels", "test_studies", "test_notebooks",
                 "test_hardware", "test_boundary", "test_urdf", "test_property",
                 "test_extending", "test_simulation", "test_bench", "test_robot",
                 "test_usability")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.stem, len(rank)))  # stable: a module's order


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _current["test"] = item.nodeid
    yield
    _current["test"] = "(between tests)"


def pytest_runtest_logreport(report):
    """Each test's phases by module (in the controller only, which sees every worker's)."""
    if "PYTEST_XDIST_WORKER" not in os.environ:
        _by_module[report.nodeid.split("::")[0]] += report.duration


def _budget() -> dict:
    return {"modules": dict(_by_module), "tests": {k: list(v) for k, v in _by_test.items()},
            "programs": {k: list(v) for k, v in _by_program.items()},
            "big_compiles": dict(_big)}


def pytest_sessionfinish(session):
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:  # an xdist worker: hand the counts to the controller
        workeroutput["compile_budget"] = json.dumps(_budget())


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """xdist's controller: add up a finished worker's counts."""
    budget = json.loads(getattr(node, "workeroutput", {}).get("compile_budget", "{}") or "{}")
    for name, (n, xla, trace) in budget.get("tests", {}).items():
        row = _by_test[name]
        row[0] += n
        row[1] += xla
        row[2] += trace
    for name, (n, secs) in budget.get("programs", {}).items():
        prog = _by_program[name]
        prog[0] += n
        prog[1] += secs
    for name, rows in budget.get("big_compiles", {}).items():
        _big[name].extend(rows)


def pytest_terminal_summary(terminalreporter, config):
    if hasattr(config, "workeroutput") or not _by_test:
        return
    tr = terminalreporter
    n = sum(r[0] for r in _by_test.values())
    xla = sum(r[1] for r in _by_test.values())
    trace = sum(r[2] for r in _by_test.values())
    tr.write_sep("=", f"compile budget: {n} XLA compiles, {xla:.0f} s of XLA, {trace:.0f} s of "
                      f"tracing and lowering (this process and its workers, not subprocesses)")
    tr.write_line("test modules by time (s, set-up + call + tear-down, all workers):")
    for name, secs in sorted(_by_module.items(), key=lambda kv: -kv[1]):
        tr.write_line(f"  {secs:7.1f}  {name}")
    tr.write_line("tests by compile time (XLA + trace, s; compiles):")
    for name, (k, x, t) in sorted(_by_test.items(), key=lambda kv: -kv[1][1] - kv[1][2])[:15]:
        tr.write_line(f"  {x + t:7.1f}  {k:4d}  {name}")
    tr.write_line("programs by XLA compile time (s; compiles):")
    for name, (k, s) in sorted(_by_program.items(), key=lambda kv: -kv[1][1])[:15]:
        tr.write_line(f"  {s:7.1f}  {k:4d}  {name}")
    out = os.environ.get("JAXBIMAN_COMPILE_BUDGET")
    if out:
        Path(out).write_text(json.dumps({"when": time.strftime("%Y-%m-%dT%H:%M:%S"),
                                         **_budget()}, indent=1))


@pytest.fixture
def saved_figures(monkeypatch):
    """``{file name: Figure}`` of every figure the test saves (the file is written as usual), so
    a test of a command that writes figures can check what they show, not only that a file
    exists."""
    from matplotlib.figure import Figure

    saved = {}
    original = Figure.savefig

    def record(self, fname, *args, **kwargs):
        saved[Path(str(fname)).name] = self
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return saved
