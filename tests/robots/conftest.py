"""Fixtures of the Spot SDK tests: a TLS gRPC stand-in on 127.0.0.1 per test, credentials in
a private environment, and a profile with short horizons so faults resolve in seconds."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from spot_helpers import FAST, PASSWORD, USER
from spot_missions import CONFIGS


@pytest.fixture
def spot_env() -> dict[str, str]:
    return {"BOSDYN_CLIENT_USERNAME": USER, "BOSDYN_CLIENT_PASSWORD": PASSWORD}


@pytest.fixture
def standin() -> Iterator[Any]:
    pytest.importorskip("bosdyn.client", reason="needs the [spot] extra")
    from culvert_vision.robots.spot_sdk.standin.server import running_standin

    with running_standin(username=USER, password=PASSWORD) as server:
        yield server


@pytest.fixture
def spot_cfg(standin: Any) -> Callable[..., Any]:
    from culvert_vision.robots.spot_sdk.config import SpotSdkConfig

    def make(**overrides: Any) -> SpotSdkConfig:
        return SpotSdkConfig(
            host=standin.host, port=standin.port, ca_file=standin.ca_path, **{**FAST, **overrides}
        )

    return make


@pytest.fixture
def make_base(
    spot_cfg: Callable[..., Any], spot_env: dict[str, str]
) -> Iterator[Callable[..., Any]]:
    from culvert_vision.robots.spot_sdk.backend import SpotSdkBase

    made: list[Any] = []

    def make(culvert_length_m: float = 20.0, anchor_path: Any = None, **overrides: Any) -> Any:
        b = SpotSdkBase(
            spot_cfg(**overrides),
            culvert_length_m=culvert_length_m,
            anchor_path=anchor_path,
            environ=spot_env,
        )
        made.append(b)
        return b

    yield make
    for b in made:
        b.disconnect()


@pytest.fixture
def mission_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[[Any], Any]:
    """The shipped profile pointed at a stand-in, fast; a rig whose gimbal settles at once."""
    monkeypatch.setenv("BOSDYN_CLIENT_USERNAME", USER)
    monkeypatch.setenv("BOSDYN_CLIENT_PASSWORD", PASSWORD)
    rig = (CONFIGS / "rig" / "spot-zed2i-blackfly.yaml").read_text()
    for a, b in (("slew_deg_s: 60.0", "slew_deg_s: 3000.0"), ("settle_s: 5.0", "settle_s: 0.02")):
        assert a in rig
        rig = rig.replace(a, b)
    (tmp_path / "rig.yaml").write_text(rig.replace("axial_speed_m_s: 0.3", "axial_speed_m_s: 3.0"))

    def options(standin: Any) -> Any:
        from culvert_vision.app.launch import LaunchOptions

        prof = (CONFIGS / "robots" / "spot-sdk-sim.yaml").read_text()
        for a, b in (
            ("port: 50051", f"port: {standin.port}"),
            ("ca_file: spot-standin/ca.pem", f"ca_file: {standin.ca_path}"),
            ("max_speed_m_s: 0.3", "max_speed_m_s: 3.0"),
            ("renew_every_s: 0.5", "renew_every_s: 0.3\n    poll_s: 0.03\n    rpc_timeout_s: 0.6"),
            ("max_lateral_m: 0.25", "max_lateral_m: 0.25\n    estop_timeout_s: 2.0"),
        ):
            assert a in prof
            prof = prof.replace(a, b)
        # the simulated gimbal and cameras spend wall time too (clock: wall): keep it short
        fast = "{backend: sim, mech_settle_s: 0.0, camera1_capture_s: 0.0, camera2_capture_s: 0.0}"
        assert "  pan_tilt: {backend: sim}" in prof
        prof = prof.replace("  pan_tilt: {backend: sim}", f"  pan_tilt: {fast}")
        path = tmp_path / f"spot-{standin.port}.yaml"
        path.write_text(prof)
        return LaunchOptions.of(
            sim="smoke",
            vlm="sim-oracle",
            oracle_latency_s=0.0,
            robot=str(path),
            rig=str(tmp_path / "rig.yaml"),
            camera_scale=0.25,
        )

    return options
