"""Fixtures of the Spot SDK tests: a TLS gRPC stand-in on 127.0.0.1 per test, credentials in
a private environment, and a profile with short horizons so faults resolve in seconds."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
from spot_helpers import FAST, PASSWORD, USER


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
