"""Sweeps (vmap, resume after interruption), gradient tuning and the command line."""

import json

import numpy as np
import pytest

from jaxbiman import cli, simulate, sweep, tuning
from jaxbiman.scenarios import paper_scenario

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
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(base, AXES, out=tmp_path, chunk=2, progress=interrupt)
    done = sorted(p.name for p in (tmp_path / "chunks").glob("chunk_*.npz"))
    assert done == ["chunk_00000.npz", "chunk_00001.npz"]  # nothing computed is lost
    stamp = (tmp_path / "chunks" / "chunk_00000.npz").stat().st_mtime_ns
    res = sweep.run_sweep(base, AXES, out=tmp_path, chunk=2)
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
        sweep.run_sweep(base, {"vibration.amplitude": [1.0]}, out=tmp_path, chunk=2)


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


def test_sweep_validates_every_condition_first(base):
    with pytest.raises(ValueError, match="ball.mass"):
        sweep.run_sweep(base, {"ball.mass": [1.0, -1.0]})


def test_float32_sweep_and_tune_stay_float32():
    """Issue 8: axis values and log-gains take the scenario's dtype (was a scan carry
    float32 vs float64 error)."""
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
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "jaxbiman.cli", "--no-cache", "--cpu-devices",
                          "2", "info"], capture_output=True, text=True, check=True).stdout
    assert "JAX: 2 cpu device(s)" in out and "float64 on" in out


def test_importing_changes_no_global_state_and_float32_warns():
    import subprocess
    import sys

    script = (
        "import warnings, jax, matplotlib\n"
        "backend = matplotlib.get_backend()\n"
        "import jaxbiman as jb\n"
        "import jaxbiman.plots\n"
        "assert not jax.config.jax_enable_x64, 'import switched on float64'\n"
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
    assert "--cpu-devices must be >= 1" in capsys.readouterr().err


def test_cli_sweep_writes_results(tmp_path, capsys):
    out = tmp_path / "sw"
    code = cli.main(["--no-cache", "sweep", "--scenario", "task_space", "--steps", "120",
                     "--axis", "vibration.amplitude=0:10:2", "--out", str(out)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["conditions"] == 2 and doc["completed"] == 2
    assert (out / "sweep.png").exists() and (out / "results.tsv").exists()


def test_cli_axis_parse_errors():
    with pytest.raises(Exception, match="PATH=VALUES"):
        cli._parse_axis("vibration.amplitude")


def test_reproduce_writes_figures_tables_and_json(tmp_path):
    """The main job end to end on a short horizon (the claims are tested on the full one)."""
    from jaxbiman.reproduce import run_reproduction

    lines = []
    doc = run_reproduction(tmp_path, progress=lines.append, n_steps=300)
    for name in ("fig4_tracking.png", "fig5_task_adaptation.png", "fig7_tracking_error.png",
                 "fig8_adaptation_compare.png", "fig9_joint_adaptation.png", "summary.md"):
        assert (tmp_path / name).stat().st_size > 0, name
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
        "r = run_sweep(paper_scenario('task_space', n_steps=60),\n"
        "              {'vibration.amplitude': [0.0, 5.0, 10.0]}, chunk=3)\n"
        "print(json.dumps(r['rms_tracking_error'].tolist()))\n"
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=600, check=True)
    sharded = np.asarray(json.loads(out.stdout.strip().splitlines()[-1]))
    local = sweep.run_sweep(paper_scenario("task_space", n_steps=60),
                            {"vibration.amplitude": [0.0, 5.0, 10.0]}, chunk=3)
    assert sharded.shape == (3, 2)
    np.testing.assert_allclose(sharded, local["rms_tracking_error"], rtol=1e-10)
