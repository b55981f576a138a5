"""Full-resolution frames from a driver in another process, under CPU load (issue 25): the
Blackfly's 2448 x 2048 ``bgr8`` close-ups (15 MB) and the ZED's 1280 x 720 ``bgra8`` colour
with ``32FC1`` depth, published by the driver-shaped simulator, reach a mission run as
``ros2 inspect --profile`` with the shipped profile's QoS and transport: every close-up taken.
A profile that subscribes the close-ups best effort is stopped by the pre-flight, which names
the setting. Slow (a minute on a loaded 2-core machine); the 66 m figures are in
``benchmarks/ros2_full_resolution.py``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

pytestmark = pytest.mark.slow

DOMAIN = 40 + os.getpid() % 11  # the suite's other ROS 2 tests use 100..232
LOAD_PROCS = 2  # busy processes beside driver and mission (bounded by the test's lifetime)


def _profile(path: Path, **camera2: Any) -> Path:
    from culvert_vision.ros2.drivers.profile import load_driver_profile

    d = yaml.safe_load(load_driver_profile("spot-ros2-zed-flir").source)
    dev = d["devices"]
    # a loaded machine: frames of 15 MB take longer than the shipped timeouts assume
    dev["camera1"] |= {"stale_after_s": 10.0, "pair_timeout_s": 20.0}
    dev["camera2"] |= {"trigger_timeout_s": 30.0, **camera2}
    dev["base"] |= {"stale_after_s": 10.0, "max_clock_skew_s": 600.0}
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "culvert_vision.cli.main", *args]


@pytest.fixture(scope="module")
def driver(interfaces: None, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The driver simulator at full resolution, and a CPU load, in processes of their own."""
    tmp = tmp_path_factory.mktemp("fullres")
    profile = _profile(tmp / "profile.yaml")
    cmd = _cli("ros2", "bridge", "--profile", str(profile), "--scene", "smoke")
    cmd += ["--camera-scale", "0.25", "--full-resolution", "--camera2-encoding", "bgr8"]
    cmd += ["--rate", "10", "--domain-id", str(DOMAIN)]
    log = tmp / "bridge.log"
    procs = [subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT)]
    busy = "import time\nt=time.monotonic()+600\nwhile time.monotonic()<t: pass"
    procs += [subprocess.Popen([sys.executable, "-c", busy]) for _ in range(LOAD_PROCS)]
    try:
        yield profile
    finally:
        for p in procs:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def _inspect(profile: Path, out: Path) -> subprocess.CompletedProcess[str]:
    cmd = _cli("ros2", "inspect", "--profile", str(profile), "--length", "5")
    cmd += ["--waypoint-spacing", "5", "--domain-id", str(DOMAIN), "--out", str(out)]
    cmd += ["--no-report"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("FAST")}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=env)


def _journal(run: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run / "journal.jsonl").open()]


def test_full_resolution_close_ups_are_all_taken_under_load(driver: Path, tmp_path: Path) -> None:
    from PIL import Image

    r = _inspect(driver, tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (run,) = list(tmp_path.iterdir())
    j = _journal(run)
    caps = [e["event"]["capture"] for e in j if e["type"] == "capture"]
    assert caps, [e["type"] for e in j]
    assert not [e for e in j if e["type"] == "fault"]
    pre = {c["name"]: c for e in j if e["type"] == "preflight" for c in e["checks"]}
    assert pre["device.camera2.qos"]["ok"] and pre["device.camera1.qos"]["ok"]
    assert pre["device.camera2.transport"]["ok"]
    meta = json.loads((run / "mission.json").read_text())["ros2"]["robot_profile"]
    assert meta["frames_transport"] == "shm"
    xml = Path(meta["fastdds_profiles_file"]).read_text()
    assert "<type>SHM</type>" in xml
    sizes = {Image.open(p).size for p in (run / "closeups").iterdir()}
    assert sizes == {(2448, 2048)}, sizes
    frames = {Image.open(p).size for p in (run / "frames").iterdir() if p.suffix == ".png"}
    assert (1280, 720) in frames, frames


def test_close_ups_subscribed_best_effort_are_stopped_at_pre_flight(
    driver: Path, tmp_path: Path
) -> None:
    profile = _profile(tmp_path / "best-effort.yaml", reliability="best_effort")
    r = _inspect(profile, tmp_path / "runs")
    assert r.returncode == 2, r.stdout[-3000:] + r.stderr[-3000:]
    text = " ".join((r.stdout + r.stderr).split())
    assert "device.camera2.qos" in text
    assert "Set devices.camera2.reliability: reliable" in text
