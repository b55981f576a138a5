"""A tiny Robot for the bridge tests: the library's fake clock and scripted pan-tilt, a base
that stops a little long, and cameras that paint their pose into the image, so a frame that
crossed the graph can be checked value by value."""

from __future__ import annotations

import numpy as np

from culvert_vision.config.rig import load_rig
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import FlagDevice, HardwareFault, MoveResult, Robot
from culvert_vision.mission.testing import FakeClock, FaultPlan, ScriptedBase, ScriptedPanTilt
from culvert_vision.perception.observation import Camera1Frame, Camera2Frame


def small_rig() -> Rig:
    import dataclasses

    rig = load_rig()
    return dataclasses.replace(
        rig, camera1=rig.camera1.scaled(64, 36), camera2=rig.camera2.scaled(48, 40)
    )


class Dev(FlagDevice):
    def __init__(self) -> None:
        super().__init__()
        self.log: list[tuple[object, ...]] = []


class Base(ScriptedBase):
    """The library's scripted base, but it stops a little long, as a real base does, logs
    its calls and e-stops past ``fail_beyond_m``."""

    def __init__(self, clock: FakeClock, rig: Rig) -> None:
        super().__init__(clock, rig.base_speed_m_s, FaultPlan())
        self.fail_beyond_m = 1e9
        self.log: list[tuple[object, ...]] = []

    def move_to(self, x_m: float) -> MoveResult:
        if x_m > self.fail_beyond_m:
            raise HardwareFault("base", f"e-stop: x = {x_m} is past the end")
        done = super().move_to(x_m)
        self.x = x_m + 1e-4
        self.log.append(("move", x_m))
        return MoveResult(self.x, done.duration_s)

    def stop(self) -> None:
        self.log.append(("stop",))


class Lights(Dev):
    def set_flood(self, on: bool) -> None:
        self.log.append(("flood", on))

    def set_inspection(self, on: bool, level: float = 1.0) -> None:
        self.log.append(("inspection", on, level))

    def all_off(self) -> None:
        self.log.append(("all_off",))


class Camera1(Dev):
    def __init__(self, clock: FakeClock, rig: Rig, base: Base) -> None:
        super().__init__()
        self.clock, self.rig, self.base = clock, rig, base

    @property
    def camera(self):  # type: ignore[no-untyped-def]
        return self.rig.camera1

    def capture(self) -> Camera1Frame:
        c = self.rig.camera1
        rng = np.random.default_rng(int(self.base.x * 1000))
        rgb = rng.integers(0, 256, (c.height, c.width, 3), dtype=np.uint8)
        depth = rng.uniform(0.3, 3.0, (c.height, c.width)).astype(np.float32)
        depth[0, 0] = np.nan
        mask = (rgb[..., 0] > 200).astype(np.int16)
        self.clock.sleep(0.1)
        return Camera1Frame(
            rgb,
            depth,
            c,
            self.rig.T_S_C1(self.base.x),
            self.base.x,
            self.clock.now(),
            truth={"defect_mask": mask, "defect_ids": ["D1"], "x_true_m": self.base.x},
        )


class Camera2(Dev):
    def __init__(self, clock: FakeClock, rig: Rig, base: Base, pt: ScriptedPanTilt) -> None:
        super().__init__()
        self.clock, self.rig, self.base, self.pt = clock, rig, base, pt

    @property
    def camera(self):  # type: ignore[no-untyped-def]
        return self.rig.camera2

    def capture(self) -> Camera2Frame:
        c = self.rig.camera2
        rng = np.random.default_rng(int(self.pt.pan * 1e4) % 2**31)
        rgb = rng.integers(0, 256, (c.height, c.width, 3), dtype=np.uint8)
        self.clock.sleep(0.2)
        pan, tilt = self.pt.read()
        return Camera2Frame(
            rgb,
            c,
            pan,
            tilt,
            self.base.x,
            self.rig.T_S_C2(pan, tilt, self.base.x),
            self.clock.now(),
            truth={"defect_mask": np.zeros((c.height, c.width), np.int16)},
        )


def fake_robot(rig: Rig) -> Robot:
    clock = FakeClock()
    base = Base(clock, rig)
    pt = ScriptedPanTilt(clock, rig, FaultPlan())
    return Robot(
        base, pt, Camera1(clock, rig, base), Camera2(clock, rig, base, pt), Lights(), clock
    )
