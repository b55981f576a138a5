"""make_proposer / make_assessor wire every backend through to its implementation."""

from __future__ import annotations

import pytest

from culvert_vision.app.vlm import BACKENDS, BackendError, make_assessor, make_proposer


def test_sim_oracle_options_reach_the_error_model() -> None:
    oracle = pytest.importorskip("culvert_vision.sim.oracle")
    p = make_proposer(
        "sim-oracle", scene="smoke", miss_rate=0.25, jitter=0.01, latency_s=3.0, seed=7
    )
    assert isinstance(p, oracle.SimOracleProposer)
    assert p.error_model.miss_rate == 0.25 and p.error_model.latency_s == 3.0 and p.seed == 7
    a = make_assessor("sim-oracle", scene="smoke", assess_flip_rate=0.1)
    assert isinstance(a, oracle.SimOracleAssessor) and a.error_model.assess_flip_rate == 0.1
    with pytest.raises(BackendError, match="needs the simulated scene"):
        make_proposer("sim-oracle")
    with pytest.raises(BackendError, match="does not take option"):
        make_proposer("sim-oracle", scene="smoke", miss=0.1)


def test_replay_needs_a_run_dir(tmp_path: object) -> None:
    pytest.importorskip("culvert_vision.mission.replay")
    with pytest.raises(BackendError, match="run_dir"):
        make_assessor("replay")
    with pytest.raises(BackendError, match="does not take"):
        make_proposer("replay", run_dir=".", model="x")


def test_names_are_normalised() -> None:
    assert make_proposer("Offline").name == "offline"
    assert make_proposer("OPENAI_COMPATIBLE", base_url="http://127.0.0.1:9/v1", model="m").name == (
        "openai-compatible"
    )
    assert set(BACKENDS) == {"openai", "openai-compatible", "offline", "sim-oracle", "replay"}
