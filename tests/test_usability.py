"""What a new user trips on: typo suggestions with the full path, files named in
every error about them, gains kept with their scenario, full-horizon tuned scenarios, one
meaning of --steps, replace refusing bad values, progress inside a chunk, repeated grid values,
readable tables and files, and the rollout animation. Short horizons throughout."""

import json

import jax
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import cli, executables, plots, sweep
from jaxbiman.engine.scenarios import Scenario


@pytest.fixture(scope="module")
def base():
    return jb.paper_scenario("task_space", n_steps=20)


def _cli_error(argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--no-cache"] + argv)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert "Traceback" not in err, err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("call, words", [
    (lambda sc: sc.replace(ball__mas=1.0), ["path 'ball.mas'", "did you mean 'mass'?"]),
    (lambda sc: sc.replace(vibraton__amplitude=1.0),
     ["path 'vibraton.amplitude'", "did you mean 'vibration'?"]),
    (lambda sc: sc.replace(controller__task__q_stifness=1.0),
     ["path 'controller.task.q_stifness'", "'q_stiffness'"]),
    (lambda sc: jb.run_sweep(sc, {"vibration.amplitud": [1.0, 2.0]}),
     ["path 'vibration.amplitud'", "did you mean 'amplitude'?"]),
    (lambda sc: sc.with_gains({"controller.kapa": 10.0}),
     ["path 'controller.kapa'", "did you mean 'kappa'?"]),
    (lambda sc: jb.RobustObjective(sc, ["controller.margn"], {"push.amplitude": [1.0]}),
     ["path 'controller.margn'", "'margin'"]),
])
def test_an_unknown_field_names_its_full_path_and_the_closest_names(base, call, words):
    with pytest.raises(AttributeError) as err:
        call(base)
    for w in words:
        assert w in str(err.value), str(err.value)


def test_from_dict_suggests_the_closest_field():
    with pytest.raises(ValueError, match=r"Scenario.ball.mas is not a field of Ball; did you "
                                         r"mean 'mass'\?"):
        Scenario.from_dict({"ball": {"mas": 1.0}})


def test_cli_axis_typo_is_one_line_with_a_suggestion(capsys):
    line = _cli_error(["sweep", "--steps", "5", "--axis", "vibration.amplitud=1,2"], capsys)
    assert "did you mean 'amplitude'?" in line and "vibration.amplitud" in line


def test_errors_about_files_name_the_file(base, tmp_path):
    res = jb.run_sweep(base, {"vibration.amplitude": [1.0, 2.0]}, out=tmp_path / "s",
                       engine="reference")
    assert len(res["completed"]) == 2
    (tmp_path / "s" / "results.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="results.npz is damaged.*run the sweep again"):
        sweep.load_sweep(tmp_path / "s")
    (tmp_path / "s" / "sweep.json").write_text("{broken")
    with pytest.raises(ValueError, match="sweep.json is damaged"):
        sweep.load_sweep(tmp_path / "s")
    bad = tmp_path / "gains.json"
    bad.write_text("{'controller.kappa': 3")
    with pytest.raises(ValueError, match=r"gains.json is not JSON"):
        base.with_gains(bad)


def test_a_store_of_another_sweep_says_what_differs(base, tmp_path):
    jb.run_sweep(base, {"vibration.amplitude": [1.0, 2.0]}, out=tmp_path, engine="reference")
    with pytest.raises(ValueError, match=r"axes: .* there, .* now"):
        jb.run_sweep(base, {"vibration.amplitude": [1.0, 3.0]}, out=tmp_path,
                     engine="reference")
    with pytest.raises(ValueError, match=r"base scenario differs at Scenario.ball.mass"):
        jb.run_sweep(base.replace(ball__mass=2.0), {"vibration.amplitude": [1.0, 2.0]},
                     out=tmp_path, engine="reference")


@pytest.mark.parametrize("changes, words", [
    ({"ball__mass": -1.0}, "Scenario.ball.mass = -1 is out of range"),
    ({"ball__mass": float("nan")}, "Scenario.ball.mass must be finite"),
    ({"ball__stiffness": float("inf")}, "Scenario.ball.stiffness must be finite"),
    ({"q0": np.zeros(3)}, "Scenario.q0 must have shape (2, 6)"),
    ({"trajectory__profile": "zigzag"}, "Scenario.trajectory.profile must be one of"),
    ({"n_steps": -5}, "Scenario.n_steps = -5 is out of range"),
])
def test_replace_refuses_what_validate_refuses(base, changes, words):
    with pytest.raises(ValueError) as err:
        base.replace(**changes)
    assert words in str(err.value)
    batch = base.replace(vibration__amplitude=np.array([1.0, 2.0]))  # a batch for vmap is fine
    assert np.shape(batch.vibration.amplitude) == (2,)


def test_a_repeated_grid_value_is_refused(base):
    with pytest.raises(ValueError, match="holds 5.0 more than once"):
        jb.run_sweep(base, {"vibration.amplitude": [5.0, 1.0, 5.0]})
    res = jb.run_sweep(base, {"vibration.amplitude": [5.0, 5.0]}, product=False,
                       engine="reference")  # per-condition values may repeat
    assert len(res["completed"]) == 2


def test_progress_inside_a_chunk(base, monkeypatch):
    """The compile time is printed, and a chunk that runs longer than the heartbeat says it is
    still running. On one device a chunk is never padded (the padding to a multiple of two
    devices is checked in a two-device process by test_studies' sharded sweep)."""
    monkeypatch.setattr(sweep, "HEARTBEAT_S", 0.005)
    executables.clear()  # a program compiled by an earlier test would be reused
    lines = []
    jb.run_sweep(base.replace(n_steps=200), {"vibration.amplitude": [1.0, 2.0, 3.0]},
                 chunk=4, progress=lines.append, engine="reference")
    text = "\n".join(lines)
    assert "compiled in" in text
    assert "chunk 1/1 running:" in text
    assert len(jax.local_devices()) == 1 and "padded" not in text, text


def test_cli_gains_keep_their_scenario_and_tuned_files_the_full_horizon(tmp_path, capsys):
    out = tmp_path / "tune"
    assert cli.main(["--no-cache", "tune", "--param", "controller.kappa", "--steps", "1",
                     "--steps-horizon", "20", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "--steps is deprecated" in captured.err and "--updates" in captured.err
    doc = json.loads((out / "tuned.json").read_text())
    assert doc["scenario"] == "hybrid_external" and doc["tuning_n_steps"] == 20
    assert doc["initial"]["controller.kappa"] == 20.0  # exactly, not 19.999999999999996
    tuned = Scenario.from_dict(json.loads((out / "tuned_scenario.json").read_text()))
    assert tuned.n_steps == jb.paper_scenario("hybrid_external").n_steps  # the full horizon
    assert float(tuned.controller.kappa) == pytest.approx(doc["gains"]["controller.kappa"])
    # sweep --gains without --scenario: the scenario the gains were tuned on
    assert cli.main(["--no-cache", "sweep", "--gains", str(out / "tuned.json"), "--axis",
                     "push.amplitude=10,20", "--steps", "10", "--engine", "reference",
                     "--out", str(tmp_path / "sweep")]) == 0
    assert "sweep of hybrid_external" in capsys.readouterr().err
    saved = Scenario.from_dict(json.loads((tmp_path / "sweep" / "scenario.json").read_text()))
    assert saved.controller.margin_space == tuned.controller.margin_space
    line = _cli_error(["sweep", "--scenario", "task_space", "--gains", str(out / "tuned.json"),
                       "--axis", "push.amplitude=10,20", "--steps", "10"], capsys)
    assert "was tuned on scenario 'hybrid_external', not --scenario 'task_space'" in line


def test_help_shows_a_zero_default(capsys):
    with pytest.raises(SystemExit):
        cli.main(["tune", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "CMA-ES sampling seed (default: 0)" in text
    assert "--updates" in text and "gradient updates (default: 20)" in text


def test_the_cli_offers_what_the_registries_hold(monkeypatch):
    """An arm added to jaxbiman.arms.ARMS is a choice of --arm without a CLI edit; the law
    forms and engines come from their modules."""
    from jaxbiman import arms

    monkeypatch.setitem(arms.ARMS, "my_arm", arms.ARMS["ur5"])
    parser = cli.build_parser()
    assert parser.parse_args(["info", "--arm", "my_arm"]).arm == "my_arm"
    assert parser.parse_args(["reproduce", "--arm", "my_arm"]).arm == "my_arm"
    assert parser.parse_args(["tune", "--param", "controller.kappa", "--engine",
                              "reference"]).engine == "reference"


def test_summary_tables_say_their_units():
    from jaxbiman.studies.reproduce import format_table

    d = {"completed": True, "failure": None, "failure_time_s": None,
         "rms_tracking_error": [0.1, 0.1], "rms_position_error_m": [0.005, 0.005],
         "peak_stiffness_diag": [[0.0] * 6] * 2, "peak_damping_diag": [[0.0] * 6] * 2,
         "effort": [1.0, 1.0], "adaptive_effort": [1.0, 1.0]}
    head = format_table({"x": d}).splitlines()[0]
    for words in ("(N/m)", "(N s/m)", "(N² m² s)", "left / right", "‖ε_x‖"):
        assert words in head, head


def test_animation_has_its_frames_and_a_small_file(tmp_path):
    from PIL import Image

    sc = jb.paper_scenario("no_adaptation", n_steps=200)  # drops at 0.149 s
    log = jb.rollout(sc, engine="reference")
    anim = plots.animate(log, sc, frames=6, title="no adaptation")
    path = plots.save_gif(anim, tmp_path / "a.gif")
    assert 0 < path.stat().st_size < 2_000_000
    assert Image.open(path).n_frames == 6
    from jaxbiman.views.animation import joint_positions

    joints = joint_positions(log, sc.arm, [0])  # one Arm: twins
    np.testing.assert_allclose(joints[0, :, -1], np.asarray(log.x)[0], atol=1e-12)  # hands
    with pytest.raises(ValueError, match="frames"):
        plots.animate(log, sc, frames=1)


_GLOBAL_STATE = """
import json, jax, matplotlib
def state():
    return {"x64": jax.config.jax_enable_x64, "cache": jax.config.jax_compilation_cache_dir,
            "devices": jax.config.jax_num_cpu_devices, "backend": matplotlib.get_backend()}
before = state()
import jaxbiman, jaxbiman.views.plots, jaxbiman.cli, jaxbiman.bench
imported = state()
folder = jaxbiman.use_compilation_cache(FOLDER)
print(json.dumps([before, imported, state(), str(folder)]))
"""


def test_importing_changes_no_global_state_and_the_cache_is_one_call(tmp_path):
    """In a fresh process: importing the package (plots, the command line and the bench
    included) leaves JAX's precision, device count and cache and matplotlib's backend as they
    were; jb.use_compilation_cache is the one call that sets the cache folder."""
    import json
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "MPLBACKEND", "JAX_ENABLE_X64")}
    code = _GLOBAL_STATE.replace("FOLDER", repr(str(tmp_path / "xla")))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True).stdout
    before, imported, after, folder = json.loads(out.strip().splitlines()[-1])
    assert imported == before
    assert folder == str(tmp_path / "xla") and (tmp_path / "xla").is_dir()
    assert after == {**before, "cache": folder}
