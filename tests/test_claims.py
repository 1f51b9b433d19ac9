"""End-to-end: one test per claim of the paper, on the built-in defaults (4.8 s, 1 ms).

Each asserts what the simulation honestly gives; where the paper's claim is only partly met
(stiffness and damping "reduced by more than ten times") the measured ratio is asserted as
found and reported in the README rather than tuned.
"""

import numpy as np
import pytest

from jaxbiman import metrics, simulate
from jaxbiman.reproduce import claims
from jaxbiman.scenarios import PAPER_SCENARIOS, paper_scenario


@pytest.fixture(scope="module")
def paper():
    return {n: metrics.to_json(simulate.evaluate(paper_scenario(n))) for n in PAPER_SCENARIOS}


def _rms(d):
    return float(np.mean(d["rms_tracking_error"]))


def test_claim_i_adaptation_is_needed_to_complete_the_task(paper):
    na, ts = paper["no_adaptation"], paper["task_space"]
    assert not na["completed"] and na["failure"] == "dropped"
    assert na["failure_time_s"] < 1.0  # "tracking errors increase very rapidly"
    assert ts["completed"]
    assert max(ts["rms_position_error_m"]) < 0.01  # under 1 cm RMS over the whole move


def test_claim_ii_hybrid_tracks_better_under_the_push(paper):
    te, hy = paper["task_space_external"], paper["hybrid_external"]
    assert te["completed"] and hy["completed"]
    assert _rms(hy) < 0.6 * _rms(te)
    assert max(hy["rms_position_error_m"]) < max(te["rms_position_error_m"])


def test_claim_iii_hybrid_adapts_lower_stiffness_and_damping(paper):
    te, hy = paper["task_space_external"], paper["hybrid_external"]
    for key in ("peak_stiffness_diag", "peak_damping_diag", "mean_abs_stiffness_diag",
                "mean_abs_damping_diag"):
        t, h = np.asarray(te[key])[:, :3], np.asarray(hy[key])[:, :3]
        assert np.all(h < t), key
    # the paper's "more than ten times" holds for damping, not for stiffness (README)
    row = claims(paper)[2]
    assert row["holds"]


def test_claim_iv_hybrid_needs_less_effort(paper):
    te, hy = paper["task_space_external"], paper["hybrid_external"]
    assert sum(hy["effort"]) < sum(te["effort"])
