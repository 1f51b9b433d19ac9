"""Tests of :mod:`jaxbiman.bench` that time nothing: the Pinocchio model builder agrees with
jaxbiman, the one-arm computed-torque job tracks its reference, and the tables degrade
gracefully without Pinocchio."""

from __future__ import annotations

import dataclasses
import pathlib

import jax
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import bench, sweep
from jaxbiman.engine.scenarios import paper_scenario

TOL = 1e-10


@pytest.mark.parametrize("armature", [True, False])
def test_pinocchio_model_matches_jaxbiman(armature):
    pytest.importorskip("pinocchio")
    check = bench.check_pinocchio_model(jb.puma560(armature=armature), samples=4, seed=1)
    err = check["max_abs_diff"]
    for key in ("fkine", "mass", "gravity", "bias", "coriolis_times_qd", "velocity_product",
                "coriolis_times", "forward"):
        assert err[key] < TOL, (key, err[key])


def test_ct_job_tracks_reference():
    # a fast move (0.2 s) so the 200 steps exercise the dynamics
    ref = bench.ct_reference(duration=0.2, n_steps=200)
    qs, q_end, qd_end = bench.ct_job_jax(ref=ref)
    qs = np.asarray(qs)
    assert qs.shape == ref[0].shape
    assert np.max(np.abs(ref[0][-1] - ref[0][0])) > 0.25  # the reference really moves
    assert np.max(np.abs(qs - ref[0])) < 1e-3
    assert np.max(np.abs(np.asarray(q_end) - ref[0][-1])) < 1e-3
    assert np.max(np.abs(np.asarray(qd_end))) < 0.1  # at rest at the end of the move


def test_ct_job_pinocchio_matches_jax():
    pytest.importorskip("pinocchio")
    ref = bench.ct_reference(duration=0.2, n_steps=200)
    model, info = bench.build_pinocchio_model()
    qs_pin, _, _ = bench.ct_job_pinocchio(model, info, ref)
    qs_jax, _, _ = bench.ct_job_jax(ref=ref)
    assert np.max(np.abs(qs_pin - np.asarray(qs_jax))) < 1e-9


def test_batch_axes_maps_only_the_batched_leaf():
    sc = paper_scenario("hybrid_external")
    _, in_axes = sweep.batched_scenario(sc, {"vibration.amplitude": np.linspace(0, 20, 3)})
    axes = jax.tree_util.tree_leaves(in_axes)
    assert axes == [0]


def test_pinocchio_row_says_how_to_install(monkeypatch):
    for module in (bench.sections, bench.timing):  # where the bench asks for Pinocchio
        monkeypatch.setattr(module, "import_pinocchio", lambda: None)
    cfg = dataclasses.replace(bench.QUICK, repeats=1, pin_steps=20)
    section = bench.sections.bench_pinocchio(cfg, progress=lambda msg: None)
    assert section["pinocchio"] == {"error": bench.PIN_MISSING}
    table = bench.format_table(
        {"mode": "quick", "environment": bench.environment(), "pinocchio": section}
    )
    assert bench.PIN_MISSING in table
    assert "jaxbiman (lax.scan" in table


def test_robust_update_section_reports_checkpoint_memory():
    """Section 6 on a tiny size: the table has its three rows, and XLA's memory plan of the
    update is smaller with jax.checkpoint than without (the reason it is the default)."""
    cfg = dataclasses.replace(bench.QUICK, grad_steps=40, grad_batch=2, repeats=1)
    r = bench.sections.bench_robust_update(cfg, progress=lambda msg: None)
    assert r["n_gains"] == 19 and r["ratio_to_forward"] > 1.0
    plain, cut = r["update_no_checkpoint"]["memory"], r["update"]["memory"]
    if plain is not None:
        assert cut["temp_size_in_bytes"] < plain["temp_size_in_bytes"]
    text = bench.format_table({"mode": "quick", "environment": bench.environment(), "robust": r})
    assert "plain reverse mode (compiled only)" in text and "not run" in text


def test_environment_names_the_commit_measured_and_whether_it_was_dirty(tmp_path, monkeypatch):
    """Each bench JSON's environment ties its figures to the code: the checkout's HEAD and
    whether tracked files differed from it; outside a checkout both are None."""
    import subprocess

    from jaxbiman.bench import timing

    env = bench.environment()
    root = pathlib.Path(timing.__file__).resolve().parents[2]
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                          text=True)
    if head.returncode != 0:
        assert env["commit"] is None and env["dirty"] is None
        return
    assert env["commit"] == head.stdout.strip() and isinstance(env["dirty"], bool)
    # a copy of the package outside any checkout: nothing to name
    copy = tmp_path / "pkg" / "jaxbiman" / "bench"
    copy.mkdir(parents=True)
    monkeypatch.setattr(timing, "__file__", str(copy / "timing.py"))
    assert timing.source() == {"commit": None, "dirty": None}


def test_compile_section_renders_its_readings_and_refuses_an_unknown_program():
    """Section 9's table: one row per program with its size and both waits, an error row for
    a program that failed; a program it does not know is refused by name."""
    from jaxbiman.bench import latency

    with pytest.raises(ValueError, match="unknown program 'nope'"):
        latency.measure("nope", "unused")
    cold = {"trace_lower_s": 0.6, "compile_s": 4.9, "first_result_s": 5.7, "stablehlo_ops": 4706}
    warm = {"trace_lower_s": 0.7, "compile_s": 0.3, "first_result_s": 1.1, "stablehlo_ops": 4706}
    section = {"programs": ["reference rollout", "fast sweep"],
               "readings": {"reference rollout": {"cold": cold, "warm": warm},
                            "fast sweep": {"error": "MemoryError"}}}
    text = bench.format_table({"mode": "quick", "environment": bench.environment(),
                               "compile": section})
    row = next(line for line in text.splitlines() if line.startswith("| reference rollout"))
    assert all(s in row for s in ("4,706", "4.9 s", "5.7 s", "0.3 s", "1.1 s")), row
    assert "| fast sweep" in text and "MemoryError" in text
    assert set(bench.QUICK.sections) >= {"rollout", "batch", "compile"}
    assert not set(bench.QUICK.sections) & {"robust", "arms", "mujoco"}
