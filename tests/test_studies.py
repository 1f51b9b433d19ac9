"""Sweeps (vmap, resume after interruption), gradient tuning and the command line."""

import json

import numpy as np
import pytest

from jaxbiman import cli, executables, results, simulate, sweep, tuning
from jaxbiman.engine.scenarios import paper_scenario

AXES = {"vibration.amplitude": [0.0, 10.0, 60.0], "ball.mass": [0.5, 2.0]}


@pytest.fixture(scope="module")
def base():
    return paper_scenario("task_space", n_steps=120)


def test_grid_is_the_cartesian_product():
    g = sweep.grid(AXES)
    assert g["vibration.amplitude"].tolist() == [0, 0, 10, 10, 60, 60]
    assert g["ball.mass"].tolist() == [0.5, 2.0] * 3


def test_sweep_matches_single_runs_and_resumes_after_interruption(base, tmp_path):
    calls = []

    def interrupt(msg):
        calls.append(msg)
        if sum(m.startswith("[") for m in calls) == 2:  # after the second chunk's bar line
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(base, AXES, out=tmp_path, chunk=2, progress=interrupt,
                        engine="reference")  # the store logic is engine-blind
    done = sorted(p.name for p in (tmp_path / "chunks").glob("chunk_*.npz"))
    assert done == ["chunk_00000.npz", "chunk_00001.npz"]  # nothing computed is lost
    stamp = (tmp_path / "chunks" / "chunk_00000.npz").stat().st_mtime_ns
    res = sweep.run_sweep(base, AXES, out=tmp_path, chunk=2, engine="reference")
    assert (tmp_path / "chunks" / "chunk_00000.npz").stat().st_mtime_ns == stamp  # reused
    assert res["rms_tracking_error"].shape == (6, 2)
    for i in (0, 3, 5):
        single = simulate.evaluate(base.replace(
            vibration__amplitude=res["axis:vibration.amplitude"][i],
            ball__mass=res["axis:ball.mass"][i]))
        np.testing.assert_allclose(res["rms_tracking_error"][i], single.rms_tracking_error,
                                   rtol=1e-10)
    np.testing.assert_allclose(sweep.load_sweep(tmp_path)["effort"], res["effort"])
    # a different sweep in the same folder is refused rather than mixed in
    with pytest.raises(ValueError, match="different sweep"):
        sweep.run_sweep(base, {"vibration.amplitude": [1.0]}, out=tmp_path, chunk=2,
                        engine="reference")


def test_a_store_is_not_resumed_with_the_other_engine(tmp_path):
    small = paper_scenario("task_space", n_steps=20)
    axes = {"vibration.amplitude": [0.0, 5.0]}
    sweep.run_sweep(small, axes, out=tmp_path, engine="reference")
    with pytest.raises(ValueError, match="different sweep"):
        sweep.run_sweep(small, axes, out=tmp_path, engine="fast")


def test_sweep_rejects_empty_and_unequal_axes(base):
    with pytest.raises(ValueError, match="axes is empty"):
        sweep.run_sweep(base, {})
    with pytest.raises(ValueError, match="same number"):
        sweep.run_sweep(base, {"vibration.amplitude": [0.0, 1.0, 2.0], "ball.mass": [1.0, 2.0]},
                        product=False)


@pytest.mark.parametrize("axes, product", [
    ({"vibration.amplitude": []}, True),
    ({"vibration.amplitude": [1.0, 2.0], "ball.mass": np.array([])}, True),
    ({"vibration.amplitude": [1.0], "controller.margin_space": []}, True),
], ids=["list", "array beside another", "choices"])
def test_sweep_names_an_empty_axis(base, axes, product):
    """An axis with no values is named before anything is built or compiled."""
    empty = next(k for k, v in axes.items() if len(v) == 0)
    with pytest.raises(ValueError, match=rf"axis '{empty}' has no values.*at least one value"):
        sweep.run_sweep(base, axes, product=product)

def test_sweep_validates_every_condition_first(base):
    with pytest.raises(ValueError, match="ball.mass"):
        sweep.run_sweep(base, {"ball.mass": [1.0, -1.0]})


def test_float32_sweep_and_tune_stay_float32():
    """Axis values and log-gains take the scenario's dtype, so a float32 scan carry meets no
    float64 value."""
    import jax.numpy as jnp

    from jaxbiman import cast_floating

    b = cast_floating(paper_scenario("task_space", n_steps=40), jnp.float32)
    res = sweep.run_sweep(b, {"vibration.amplitude": [0.0, 10.0]})
    assert res["rms_tracking_error"].dtype == np.float32
    assert np.all(np.isfinite(res["rms_tracking_error"]))
    r = tuning.tune(b, ["controller.margin"], steps=1)
    assert np.all(np.isfinite(r.cost)) and r.params["controller.margin"].dtype == np.float32


def test_tuning_lowers_the_cost(base):
    res = tuning.tune(base, ["controller.margin"], steps=3, learning_rate=0.2)
    assert res.cost[-1] < res.cost[0]
    assert np.all(res.params["controller.margin"][-1] > 0)
    # the same descent inside a box: every step stays in it, and the box binds
    paper = np.asarray(base.controller.margin)
    boxed = tuning.tune(base, ["controller.margin"], steps=3, learning_rate=0.2,
                        bounds={"controller.margin": (0.9 * paper, 1.1 * paper)})
    history = boxed.params["controller.margin"]
    assert np.all(history >= 0.9 * paper * (1 - 1e-12))
    assert np.all(history <= 1.1 * paper * (1 + 1e-12))
    moved = np.abs(res.params["controller.margin"][-1] / paper - 1) > 0.1
    assert moved.any()  # unbounded, some entry left the box
    np.testing.assert_allclose(np.abs(history[-1][moved] / paper[moved] - 1), 0.1, rtol=1e-9)
    with pytest.raises(ValueError, match="0 < low <= gain <= high"):
        tuning.tune(base, ["controller.margin"], steps=1, bounds={"controller.margin": (6, 7)})
    with pytest.raises(ValueError, match="controller.joint.q_force"):
        tuning.tune(base, ["controller.joint.q_force"], steps=1)  # zero gains: not in log space


def test_cli_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for command in ("info", "reproduce", "sweep", "tune", "bench"):
        assert command in text


def test_cli_info_prints_the_model(capsys):
    assert cli.main(["--no-cache", "info"]) == 0
    out = capsys.readouterr().out
    assert "31.6399" in out  # Corke's gravity load at qn, joint 2


def test_cli_gives_jax_one_device_per_requested_core():
    import os
    import subprocess
    import sys

    from jaxbiman.engine.fast import xla

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-m", "jaxbiman.cli", "--no-cache", "--cpu-devices",
                          "2", "info"], capture_output=True, text=True, check=True,
                         env=env).stdout
    assert "JAX: 2 cpu device(s)" in out and "float64 on" in out
    assert f"XLA_FLAGS {xla.with_cpu_options('')}" in out  # the CLI's XLA:CPU options


def test_importing_changes_no_global_state_and_float32_warns():
    import subprocess
    import sys

    script = (
        "import os, warnings, jax, matplotlib\n"
        "backend, flags = matplotlib.get_backend(), os.environ.get('XLA_FLAGS')\n"
        "import jaxbiman as jb\n"
        "import jaxbiman.views.plots\n"
        "assert not jax.config.jax_enable_x64, 'import switched on float64'\n"
        "assert os.environ.get('XLA_FLAGS') == flags, 'import set XLA_FLAGS'\n"
        "assert matplotlib.get_backend() == backend, 'import switched the backend'\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    jb.paper_scenario('task_space'); jb.paper_scenario('task_space')\n"
        "msgs = [str(x.message) for x in w if 'float32' in str(x.message)]\n"
        "assert len(msgs) == 1, msgs\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_cli_rejects_a_bad_device_count(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--cpu-devices", "0", "info"])
    assert e.value.code == 2
    assert "--cpu-devices: wants an integer >= 1, got 0" in capsys.readouterr().err


def test_cli_sweep_writes_results_and_reruns_from_its_scenario_file(tmp_path, capsys,
                                                                    saved_figures):
    out = tmp_path / "sw"
    code = cli.main(["--no-cache", "sweep", "--scenario", "task_space", "--steps", "120",
                     "--axis", "vibration.amplitude=0:10:2", "--out", str(out),
                     "--engine", "reference"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["conditions"] == 2 and doc["completed"] == 2
    assert (out / "sweep.png").exists() and (out / "results.tsv").exists()
    # the figure shows the table: the metric's mean against the swept amplitude, labelled
    rows = [line.split("\t") for line in (out / "results.tsv").read_text().splitlines()]
    column = rows[0].index("rms_tracking_error_mean")
    table = {float(r[0]): float(r[column]) for r in rows[1:]}
    fig = saved_figures["sweep.png"]
    (ax,) = fig.axes
    assert ax.get_xlabel() == "vibration.amplitude (N)" and ax.get_ylabel()
    line = ax.lines[0]
    np.testing.assert_allclose(line.get_xdata(), sorted(table))
    np.testing.assert_allclose(line.get_ydata(), [table[x] for x in sorted(table)], rtol=1e-5)
    again = tmp_path / "again"  # the study from its files alone
    assert cli.main(["--no-cache", "sweep", "--scenario-file", str(out / "scenario.json"),
                     "--axis", "vibration.amplitude=0:10:2", "--out", str(again),
                     "--engine", "reference"]) == 0
    capsys.readouterr()
    assert (again / "results.tsv").read_text() == (out / "results.tsv").read_text()


def test_cli_axis_parse_errors():
    with pytest.raises(Exception, match="PATH=VALUES"):
        cli._parse_axis("vibration.amplitude")


def test_reproduce_writes_figures_tables_and_json(tmp_path, saved_figures):
    """The main job end to end on a short horizon (the claims are tested on the full one)."""
    from figure_checks import line_data, unlabelled

    from jaxbiman.studies.reproduce import run_reproduction

    lines = []
    doc = run_reproduction(tmp_path, progress=lines.append, n_steps=300)
    for name in ("fig4_tracking.png", "fig5_task_adaptation.png", "fig7_tracking_error.png",
                 "fig8_adaptation_compare.png", "fig9_joint_adaptation.png", "summary.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    # what the figures show: labelled axes, finite time series over the horizon (0.3 s) ...
    figs = {k: v for k, v in saved_figures.items() if k.startswith("fig")}
    assert len(figs) == 5
    for name, fig in figs.items():
        assert unlabelled(fig) == [], name
        series = line_data(fig)
        assert series, name
        for i, x, y in series:
            assert np.all(np.isfinite(y)), (name, i)
            assert x.min() >= 0 and x.max() <= 0.3 + 1e-9, (name, i)
        assert max(x.max() for _, x, _ in series) > 0.25, name  # the run lasts the horizon
    # ... and fig. 5's stiffness panel is the summary's peak diag K_x (left arm, x, y, z)
    summary = json.loads((tmp_path / "summary.json").read_text())["scenarios"]["task_space"]
    stiffness = figs["fig5_task_adaptation.png"].axes[1]
    peaks = [np.max(np.abs(line.get_ydata())) for line in stiffness.lines[:3]]
    np.testing.assert_allclose(peaks, summary["peak_stiffness_diag"][0][:3], rtol=1e-6)
    from PIL import Image

    for name in doc["scenarios"]:  # one short animation per scenario, small files
        gif = tmp_path / f"animation_{name}.gif"
        assert 0 < gif.stat().st_size < 2_000_000, name
        assert Image.open(gif).n_frames >= 10
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert set(on_disk["scenarios"]) == {"no_adaptation", "task_space", "task_space_external",
                                         "hybrid_external"}
    fields = {"completed", "failure", "failure_time_s", "rms_tracking_error",
              "rms_position_error_m", "peak_stiffness_diag", "mean_abs_stiffness_diag",
              "peak_damping_diag", "mean_abs_damping_diag", "effort", "adaptive_effort"}
    for d in on_disk["scenarios"].values():
        assert fields <= set(d)
        assert np.shape(d["peak_stiffness_diag"]) == (2, 6)
    assert on_disk["scenarios"]["no_adaptation"]["failure"] == "dropped"
    md = (tmp_path / "summary.md").read_text()
    assert "need not add up to 100 %" in md and "(N/m)" in md  # readable tables
    assert on_disk["config"]["task_space"]["ball"]["radius"] == 0.25
    assert on_disk["config"]["task_space"]["controller"]["task"]["form"] == "per_step"
    assert doc["claims"][0]["holds"]
    assert any(line.startswith("[4/4]") for line in lines)  # progress


def test_sweep_shards_across_devices(tmp_path):
    """Two (simulated) host devices: the chunk is split across them and the numbers agree."""
    import os
    import subprocess
    import sys

    script = (
        "import jax, numpy as np, json\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "from jaxbiman import run_sweep, paper_scenario\n"
        "assert jax.device_count() == 2, jax.devices()\n"
        "lines = []\n"
        "r = run_sweep(paper_scenario('task_space', n_steps=60),\n"
        "              {'vibration.amplitude': [0.0, 5.0, 10.0]}, chunk=3,\n"
        "              engine='reference', progress=lines.append)\n"
        "assert any('3 conditions (padded to 4: a multiple of the 2 devices)' in x\n"
        "           for x in lines), lines\n"
        "print(json.dumps(r['rms_tracking_error'].tolist()))\n"
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=600, check=True)
    sharded = np.asarray(json.loads(out.stdout.strip().splitlines()[-1]))
    local = sweep.run_sweep(paper_scenario("task_space", n_steps=60),
                            {"vibration.amplitude": [0.0, 5.0, 10.0]}, chunk=3,
                            engine="reference")
    assert sharded.shape == (3, 2)
    np.testing.assert_allclose(sharded, local["rms_tracking_error"], rtol=1e-10)


# ----------------------------------------------------------------- reliability


def _tiny_sweep(out, **kw):
    return sweep.run_sweep(paper_scenario("task_space", n_steps=20),
                           {"vibration.amplitude": [0.0, 5.0, 10.0]}, out=out, chunk=1,
                           engine="reference", **kw)  # the store logic is engine-blind


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    """A finished three-chunk store and its results."""
    out = tmp_path_factory.mktemp("store")
    return out, _tiny_sweep(out)


def test_progress_says_compiling_and_prints_lines(tmp_path):
    executables.clear()  # the first run of a sweep compiles; the same sweep again reuses it
    lines, again = [], []
    first = _tiny_sweep(tmp_path / "a", progress=lines.append)
    assert lines[0].startswith("compiling the reference engine")
    assert lines[1].startswith("compiled in")
    bars = [x for x in lines if x.startswith("[")]
    assert len(bars) == 3 and not any("\r" in x for x in lines)  # one plain line per chunk
    assert "3/3 conditions" in bars[-1]
    second = _tiny_sweep(tmp_path / "b", progress=again.append)
    np.testing.assert_array_equal(second["rms_tracking_error"], first["rms_tracking_error"])
    assert again[0].startswith("reusing the reference engine for 1 conditions x 20 steps")
    assert not any(x.startswith(("compiling", "compiled")) for x in again)


def test_executables_are_reused_only_for_the_same_key_and_arguments(monkeypatch):
    import jax.numpy as jnp

    monkeypatch.setattr(executables, "SIZE", 2)
    executables.clear()
    double = lambda x: 2 * x  # noqa: E731
    a, t = executables.compiled(double, (jnp.ones(3),), "k")
    assert t > 0 and executables.ready((jnp.zeros(3),), "k")
    again, t = executables.compiled(double, (jnp.zeros(3),), "k")  # other values, same shape
    assert again is a and t == 0.0
    assert not executables.ready((jnp.zeros(4),), "k")  # another shape
    assert not executables.ready((jnp.zeros(3, jnp.int32),), "k")  # another dtype
    assert not executables.ready((jnp.zeros(3),), "other")  # another key
    executables.compiled(double, (jnp.zeros(4),), "k")
    executables.compiled(double, (jnp.zeros(5),), "k")  # evicts the least recently used
    assert not executables.ready((jnp.zeros(3),), "k") and executables.ready((jnp.zeros(5),), "k")
    np.testing.assert_array_equal(again(jnp.arange(3.0)), [0.0, 2.0, 4.0])


def test_progress_printer_overwrites_only_on_a_terminal():
    import io

    from jaxbiman import progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    for stream, expect in ((io.StringIO(), "compiling\n[#-] 1/2\n[##] 2/2\n"),
                           (Tty(), "compiling\n\r[#-] 1/2\r[##] 2/2\n")):
        show = progress.printer(stream)
        for line in ("compiling", "[#-] 1/2", "[##] 2/2"):
            show(line)
        show.close()
        assert stream.getvalue() == expect


def test_a_chunk_of_another_sweep_or_a_broken_one_is_recomputed(tiny_store, tmp_path):
    import shutil

    src, expected = tiny_store
    shutil.copytree(src, tmp_path, dirs_exist_ok=True)
    (tmp_path / "sweep.json").unlink()  # the store forgets what it holds
    (tmp_path / "results.npz").unlink()
    other = tmp_path / "other"
    sweep.run_sweep(paper_scenario("task_space", n_steps=20),
                    {"vibration.amplitude": [7.0, 8.0, 9.0]}, out=other, chunk=1,
                    engine="reference")
    shutil.copy(other / "chunks" / "chunk_00001.npz", tmp_path / "chunks" / "chunk_00001.npz")
    broken = tmp_path / "chunks" / "chunk_00002.npz"
    broken.write_bytes(broken.read_bytes()[:100])  # truncated by a crash
    with pytest.warns(UserWarning) as caught:
        res = _tiny_sweep(tmp_path)
    messages = " ".join(str(w.message) for w in caught)
    assert "chunk_00001.npz belongs to another sweep" in messages
    assert "chunk_00002.npz is unreadable" in messages
    np.testing.assert_array_equal(res["rms_tracking_error"], expected["rms_tracking_error"])


def test_a_finished_sweep_loads_from_read_only_media(tiny_store, monkeypatch):
    import builtins
    import errno
    import pathlib

    out, expected = tiny_store
    real_open = builtins.open

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    def guarded_open(file, mode="r", *args, **kwargs):
        if any(c in mode for c in "wax+"):
            read_only()
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", guarded_open)
    monkeypatch.setattr(sweep.os, "replace", read_only)
    monkeypatch.setattr(pathlib.Path, "mkdir", read_only)
    lines = []
    res = _tiny_sweep(out, progress=lines.append)
    assert "loaded from" in lines[-1] and not any(x.startswith("compiling") for x in lines)
    for k, v in expected.items():
        np.testing.assert_array_equal(res[k], v)


def test_tune_rejects_bad_arguments(base):
    for kwargs, match in [
        (dict(paths="controller.margin"), "list of dotted paths"),
        (dict(paths=["controller.margin_space"]), "controller.margin_space is not a real"),
        (dict(paths=["controller.margin"], steps=0), "steps = 0"),
        (dict(paths=["controller.margin"], learning_rate=float("nan")), "learning_rate = nan"),
        (dict(paths=["controller.margin"], learning_rate=-1.0), "learning_rate = -1.0"),
        (dict(paths=["controller.margin", "controller.margin"]), "given twice"),
        (dict(paths=[]), "paths is empty"),
    ]:
        paths = kwargs.pop("paths")
        with pytest.raises(ValueError, match=match):
            tuning.tune(base, paths, **kwargs)


def test_paper_scenario_works_under_jit_with_traced_overrides():
    import jax

    def rms(amplitude, distance):
        sc = paper_scenario("task_space", n_steps=20, vibration__amplitude=amplitude,
                            hand_distance=distance)
        return simulate.evaluate(sc).rms_tracking_error

    traced = jax.jit(rms)(10.0, 0.48)
    np.testing.assert_allclose(traced, rms(10.0, 0.48), rtol=1e-12)


def _cli_error(argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--no-cache"] + argv)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 2, err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("argv, words", [
    (["sweep", "--steps", "0", "--axis", "ball.mass=1,2"], "--steps: wants an integer >= 1"),
    (["sweep", "--axis", "ball.mass=1,2", "--axis", "ball.mass=3"], "more than once"),
    (["sweep", "--axis", "ball.mass=1,2", "--metric", "rms"], "--metric: invalid choice"),
    (["sweep", "--axis", "ball.mass=1:2:0"], "number of values must be >= 1"),
    (["sweep", "--steps", "10", "--axis", "ball.mas=1,2"], "no field 'mas'"),
    (["sweep", "--steps", "10", "--axis", "ball.mass=-1,2"], "Scenario.ball.mass"),
    (["tune", "--param", "controller.margin", "--updates", "0"], "--updates: wants an integer"),
    (["tune", "--param", "controller.margin", "--steps", "0"], "--steps: wants an integer"),
    (["tune", "--param", "controller.margin", "--steps-horizon", "0"], "--steps-horizon"),
    (["tune", "--param", "controller.margin", "--lr", "nan"], "--lr: wants a finite number"),
    (["tune", "--param", "controller.margin_space", "--updates", "1", "--steps-horizon", "5"],
     "controller.margin_space is not a real"),
    (["boundary", "--along", "push.amplitude=10"], "wants PATH=LO:HI"),
    (["boundary", "--along", "push.amplitude=400:10"], "bracket = (400.0, 10.0)"),
    (["boundary", "--along", "push.amplitud=10:400"], "along = 'push.amplitud'"),
    (["boundary", "--along", "push.amplitude=10:400", "--tol", "0"], "--tol: wants"),
    (["boundary", "--along", "push.amplitude=10:400", "--across", "push.frequency=1",
      "--across", "push.frequency=2"], "more than once"),
])
def test_cli_user_errors_are_one_line_and_exit_2(argv, words, capsys):
    line = _cli_error(argv, capsys)
    assert line.startswith(f"jaxbiman {argv[0]}: error:") and words in line, line


def test_cli_debug_shows_the_traceback():
    with pytest.raises(ValueError, match="Scenario.ball.mass"):
        cli.main(["--no-cache", "--debug", "sweep", "--steps", "10", "--axis",
                  "ball.mass=-1,2"])


def test_cli_help_shows_every_default(capsys):
    for command, default in (("sweep", "(default: 256)"), ("tune", "(default: 0.05)"),
                             ("reproduce", "(default: out/reproduce)")):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        assert default in " ".join(capsys.readouterr().out.split())


def test_sweep_scripts_write_quick_runs_apart(monkeypatch):
    import importlib.util
    from pathlib import Path

    import jaxbiman

    outs = []

    class Stop(Exception):
        pass

    def fake_sweep(base, axes, *, out, **kw):
        outs.append(out)
        raise Stop

    monkeypatch.setattr(jaxbiman, "run_sweep", fake_sweep)
    for name in ("vibration", "push", "object"):
        path = Path(__file__).parents[1] / "sweeps" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"sweep_{name}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        for argv in (["--quick"], []):
            with pytest.raises(Stop):
                module.main(argv)
    assert [str(o).split("/")[2] for o in outs] == [
        "vibration-quick", "vibration", "push-quick", "push", "object-quick", "object"]


# ----------------------------------------------------------------- sweeps at scale


@pytest.fixture(scope="module")
def labelled(base):
    return sweep.run_sweep(base.replace(n_steps=20), AXES, engine="reference")


def test_sweep_result_is_labelled_and_equals_single_runs(labelled, base):
    r = labelled
    assert r.dims == ("vibration.amplitude", "ball.mass") and r.shape == (3, 2)
    assert r.grid("rms_tracking_error").shape == (3, 2, 2)
    np.testing.assert_array_equal(r.coords("vibration.amplitude"), [0.0, 10.0, 60.0])
    sub = r.sel({"ball.mass": 2.0})
    assert sub.dims == ("vibration.amplitude",) and sub.n == 3
    one = r.sel(vibration__amplitude=10.0, ball__mass=0.5)
    single = simulate.evaluate(base.replace(n_steps=20, vibration__amplitude=10.0, ball__mass=0.5))
    np.testing.assert_allclose(one["rms_tracking_error"][0], single.rms_tracking_error,
                               rtol=1e-12)
    assert set(r.failure_names) <= {"", "dropped", "unstable"}
    with pytest.raises(KeyError, match="not on the grid"):
        r.sel({"ball.mass": 1.0})


def test_sweep_result_to_xarray(labelled):
    xr = pytest.importorskip("xarray")
    ds = labelled.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert ds["peak_stiffness_diag"].dims == ("vibration.amplitude", "ball.mass", "arm",
                                              "component")
    got = ds["rms_tracking_error"].sel({"vibration.amplitude": 60.0, "ball.mass": 2.0}).values
    np.testing.assert_array_equal(got, labelled.grid("rms_tracking_error")[2, 1])
    assert json.loads(ds.attrs["scenario"])["ball"]["radius"] == 0.25
    # each metric's own dimensions are the ones it declares, and match its values' shape
    from jaxbiman.models.metrics import Summary

    for name in Summary.names():
        assert ds[name].dims == labelled.dims + Summary.dims(name), name
    assert Summary.dims("peak_joint_damping_diag") == ("arm", "joint")
    with pytest.raises(ValueError, match="declares dimensions \\('arm',\\), but its values"):
        results.metric_dims("effort", (2, 6))


def test_load_sweep_returns_the_same_labelled_result(tmp_path, base):
    r = sweep.run_sweep(base.replace(n_steps=20), {"vibration.amplitude": [0.0, 5.0]},
                        out=tmp_path, engine="reference")
    back = sweep.load_sweep(tmp_path)
    assert back.dims == r.dims and back.meta["engine"] == "reference"
    np.testing.assert_array_equal(back.grid("effort"), r.grid("effort"))
    assert back.scenario == r.scenario


def test_samples_are_seeded_and_in_range():
    ranges = {"vibration.amplitude": (0.0, 10.0), "push.frequency": (0.1, 10.0)}
    a, b = sweep.sample(ranges, 16, seed=3), sweep.sample(ranges, 16, seed=3)
    for k, (lo, hi) in ranges.items():
        np.testing.assert_array_equal(a[k], b[k])
        assert np.all((a[k] >= lo) & (a[k] <= hi))
        strata = np.floor((a[k] - lo) / (hi - lo) * 16).astype(int)
        assert sorted(strata) == list(range(16))  # Latin hypercube: one sample per stratum
    assert not np.array_equal(sweep.sample(ranges, 16, seed=4)["push.frequency"],
                              a["push.frequency"])
    with pytest.raises(ValueError, match="low <= high"):
        sweep.sample({"ball.mass": (2.0, 1.0)}, 4)


def test_a_categorical_axis_equals_separate_sweeps(base, tmp_path):
    short = base.replace(n_steps=20)
    amps = [0.0, 10.0]
    both = sweep.run_sweep(short, {"controller.margin_space": ["joint", "task"],
                                   "vibration.amplitude": amps}, engine="reference",
                           out=tmp_path)
    assert both.dims == ("controller.margin_space", "vibration.amplitude")
    for label in ("joint", "task"):
        alone = sweep.run_sweep(short.replace(controller__margin_space=label),
                                {"vibration.amplitude": amps}, engine="reference")
        np.testing.assert_array_equal(
            both.sel({"controller.margin_space": label})["rms_tracking_error"],
            alone["rms_tracking_error"])
    back = sweep.load_sweep(tmp_path)
    np.testing.assert_array_equal(back.grid("effort"), both.grid("effort"))


def test_scenario_json_round_trips_exactly():
    import jax

    sc = paper_scenario("hybrid_external").replace(ball__mass=2.5, controller__margin_space="task",
                                                   push__point="elbow")
    again = type(sc).from_dict(json.loads(json.dumps(sc.to_dict())))
    (la, ta), (lb, tb) = jax.tree_util.tree_flatten(sc), jax.tree_util.tree_flatten(again)
    assert ta == tb
    for a, b in zip(la, lb, strict=True):
        assert np.asarray(a).dtype == np.asarray(b).dtype and np.array_equal(a, b)
    with pytest.raises(ValueError, match=r"Scenario\.ball\.mas is not a field"):
        type(sc).from_dict({"ball": {"mas": 1.0}})


def test_two_processes_share_a_sweep_and_equal_one(tmp_path):
    """jax.distributed with two local CPU processes: each computes its share of the chunks
    into the shared folder, both return the whole result, equal to a single process."""
    import socket
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    script = (
        "import json, sys, jax\n"
        "jax.config.update('jax_enable_x64', True)\n"
        f"jax.distributed.initialize('localhost:{port}', num_processes=2,"
        " process_id=int(sys.argv[1]))\n"
        "from jaxbiman import paper_scenario, run_sweep\n"
        "r = run_sweep(paper_scenario('task_space', n_steps=20),\n"
        "              {'vibration.amplitude': [0.0, 2.0, 4.0, 6.0, 8.0]},\n"
        f"              out={str(tmp_path / 'store')!r}, chunk=1, engine='reference')\n"
        "print('JSON' + json.dumps(r['rms_tracking_error'].tolist()))\n")
    procs = [subprocess.Popen([sys.executable, "-c", script, str(i)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    results = []
    for (stdout, stderr), p in zip(outs, procs, strict=True):
        assert p.returncode == 0, stderr[-2000:]
        results.append(np.asarray(json.loads(next(
            line[4:] for line in stdout.splitlines() if line.startswith("JSON")))))
    single = sweep.run_sweep(paper_scenario("task_space", n_steps=20),
                             {"vibration.amplitude": [0.0, 2.0, 4.0, 6.0, 8.0]}, chunk=1,
                             engine="reference")
    for r in results:
        np.testing.assert_allclose(r, single["rms_tracking_error"], rtol=1e-12)
    by = set()
    for f in (tmp_path / "store" / "chunks").glob("chunk_*.npz"):
        with np.load(f) as z:
            by.add(int(z["__process__"]))
    assert by == {0, 1}  # both processes computed chunks


def test_paper_studies_on_another_base_scenario(tmp_path, capsys):
    heavy = paper_scenario("task_space").replace(ball__mass=3.0, n_steps=50)
    for name in ("no_adaptation", "hybrid_external"):
        sc = paper_scenario(name, base=heavy)
        assert float(sc.ball.mass) == 3.0 and sc.n_steps == 50
        reference = paper_scenario(name, n_steps=50)
        np.testing.assert_array_equal(sc.controller.joint.q_force,
                                      reference.controller.joint.q_force)
        assert float(sc.push.amplitude) == float(reference.push.amplitude)
    line = _cli_error(["reproduce", "--scenario-file", str(tmp_path / "missing.json")], capsys)
    assert "missing.json" in line


def test_sensitivity_to_every_gain_matches_finite_differences():
    """d(pose error)/d log(gain) and d(effort)/d log(gain) by autodiff
    through the rollout against central finite differences, for every entry of every gain."""
    sc = paper_scenario("hybrid_external", n_steps=100)
    rows = tuning.sensitivity(sc)
    assert len(rows) == 47  # kappa, L (6), 3 x 6 + a, b per law
    for r in rows:
        # absolute floors from each column's scale: the error in m (~1e-3 per log-gain),
        # the effort in N^2 m^2 s (~1e2 here, whose finite differences carry ~1e-8 of noise)
        for ad, fd, floor in (("d_error", "fd_error", 1e-10), ("d_effort", "fd_effort", 1e-8)):
            assert r[ad] == pytest.approx(r[fd], rel=1e-4, abs=floor * (1 + abs(r[fd]))), r
    masked = [r for r in rows if r["path"] == "controller.joint.q_stiffness" and
              r["index"][0] >= 2]  # Gamma masks joints 3-6: no effect at all
    assert masked and all(r["d_error"] == 0.0 and r["d_effort"] == 0.0 for r in masked)
    with pytest.raises(ValueError, match="controller.joint.q_force must be > 0"):
        tuning.sensitivity(paper_scenario("task_space", n_steps=10), ["controller.joint.q_force"])


def test_robust_cost_has_a_gradient_before_and_after_a_drop():
    """The smooth barrier pushes away from the drop distance; a run that fails still
    has a finite, non-zero gradient (the failure penalty alone has none)."""
    import jax
    import jax.numpy as jnp

    # drops at 0.149 s; the horizon of test_simulation's gradients after a failure: one
    # compiled gradient program for the three
    dropped = paper_scenario("no_adaptation", n_steps=200)

    def cost(margin):
        sc = dropped.replace(controller__margin=margin)
        return tuning.robust_cost(simulate.evaluate(sc), sc)

    assert not bool(simulate.evaluate(dropped).completed)
    g = np.asarray(jax.grad(cost)(dropped.controller.margin))
    assert np.all(np.isfinite(g)) and np.any(g != 0)
    costs = jnp.array([1.0, 5.0, 2.0, 4.0])
    assert float(tuning.batch_cost(costs)) == 3.0
    assert float(tuning.batch_cost(costs, cvar=0.5)) == 4.5  # the worst half
    with pytest.raises(ValueError, match="cvar"):
        tuning.batch_cost(costs, cvar=0.0)

