"""A 66 m mission over ROS 2 with full-resolution frames, under CPU load (issue 25).

The driver-shaped simulator (``ros2 bridge --profile spot-ros2-zed-flir --full-resolution``) in
its own process publishes the Blackfly's 2448 x 2048 ``bgr8`` close-ups (15 MB) and the ZED's
1280 x 720 ``bgra8`` colour and ``32FC1`` depth (3.7 MB each); ``ros2 inspect --profile
spot-ros2-zed-flir`` (the profile as shipped: reliable cameras, shared-memory transport) runs
the culvert-110 mission (66 m) in another; ``--load N`` busy processes run beside them for the
whole mission. Prints the close-ups planned and taken, faults, wall time and the load average,
JSON on the last line.

    PYTHONPATH=src python benchmarks/ros2_full_resolution.py [--load 2] [--rate 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "culvert_vision.cli.main", *args]


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()


def run(load: int, rate: float, length: float, domain: int, out: Path) -> dict[str, Any]:
    bridge = _cli("ros2", "bridge", "--profile", "spot-ros2-zed-flir", "--scene", "culvert-110")
    bridge += ["--camera-scale", "0.25", "--full-resolution", "--camera2-encoding", "bgr8"]
    bridge += ["--rate", str(rate), "--domain-id", str(domain)]
    busy = "import time\nt=time.monotonic()+3600\nwhile time.monotonic()<t: pass"
    log = (out / "bridge.log").open("w")
    procs = [subprocess.Popen(bridge, stdout=log, stderr=subprocess.STDOUT)]
    procs += [subprocess.Popen([sys.executable, "-c", busy]) for _ in range(load)]
    try:
        cmd = _cli("ros2", "inspect", "--profile", "spot-ros2-zed-flir", "--length", str(length))
        cmd += ["--domain-id", str(domain), "--out", str(out / "runs"), "--no-report"]
        t0 = time.monotonic()
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
        wall = time.monotonic() - t0
        load_avg = os.getloadavg()
    finally:
        _stop(procs)
    runs = list((out / "runs").iterdir()) if (out / "runs").is_dir() else []
    j = [json.loads(x) for x in (runs[0] / "journal.jsonl").open()] if runs else []
    caps = [e for e in j if e["type"] == "capture"]
    # a close-up per planned stop (a stop may frame several ROIs)
    planned = sum(len(e["event"]["plan"].get("stops", [])) for e in j if e["type"] == "plan")
    return {
        "exit_code": r.returncode,
        "length_m": length,
        "rate": rate,
        "load_procs": load,
        "load_average_1_5_15": [round(x, 2) for x in load_avg],
        "closeups_taken": len(caps),
        "closeups_planned": planned,
        "faults": [e["event"].get("message") for e in j if e["type"] == "fault"],
        "wall_s": round(wall, 1),
        "tail": (r.stdout + r.stderr)[-1500:],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--load", type=int, default=2, help="busy processes beside the two")
    ap.add_argument("--rate", type=float, default=5.0, help="simulated s per wall s")
    ap.add_argument("--length", type=float, default=66.0)
    ap.add_argument("--domain-id", type=int, default=90)  # apart from the tests
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-fullres-") as d:
        res = run(a.load, a.rate, a.length, a.domain_id, Path(d))
    tail = res.pop("tail")
    print(tail)
    for k, v in res.items():
        print(f"{k}: {v}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
