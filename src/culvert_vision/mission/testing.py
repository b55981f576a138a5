"""Scripted doubles for the mission, shipped with the library (py_trees style) so that users
can script a mission without a robot or a model: a robot with a fake clock inside an ideal
cylinder (``scripted_robot``; base, pan-tilt, lights, both cameras), fault injection
(``FaultPlan``), proposers that see given wall patches (``PatchProposer``) or fail
(``FailingProposer``), and scripted assessors (``ScriptedAssessor``).

They follow the hardware and VLM protocols exactly, so a controller or runner test exercises
the same code a robot does. Nothing here reads files or the network. (The tests' simple
geometric planner lives in ``tests/mission``; missions always plan with
:mod:`culvert_vision.planning`.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from culvert_vision.core.observation import Camera1Frame, Camera2Frame, WallMosaic
from culvert_vision.core.ports import AssessmentResult, ProposalResult, RoiProposal, VlmFailure
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle, wall_point
from culvert_vision.geometry.rig import Rig
from culvert_vision.geometry.transforms import apply_transform, invert_transform
from culvert_vision.mission.hardware import (
    FlagDevice,
    HardwareFault,
    MoveResult,
    PanTiltCommand,
    Robot,
    SimulatedClock,
)
from culvert_vision.mission.records import Extent
from culvert_vision.perception.fusion import ray_cylinder_depth

# -- clock and fault injection -------------------------------------------------------------------


class FakeClock(SimulatedClock):
    """A simulated clock: ``sleep`` advances it at once; ``t`` is the time, settable."""

    simulated = True

    def __init__(self, t0: float = 0.0) -> None:
        super().__init__(t0)

    @property
    def t(self) -> float:
        return self._t

    @t.setter
    def t(self, value: float) -> None:
        self._t = float(value)


@dataclass
class FaultPlan:
    """Raise :class:`HardwareFault` on the n-th call (1-based) of named operations, e.g.
    ``FaultPlan({"base.move_to": 3, "camera2.capture": 2})``."""

    at_call: dict[str, int] = field(default_factory=dict)
    calls: dict[str, int] = field(default_factory=dict)

    def check(self, op: str) -> None:
        n = self.calls.get(op, 0) + 1
        self.calls[op] = n
        if self.at_call.get(op) == n:
            device = op.split(".")[0]
            raise HardwareFault(device, f"injected fault on call {n} of {op}")


class _Dev(FlagDevice):
    def __init__(self, faults: FaultPlan) -> None:
        super().__init__()
        self._faults = faults

    def _check(self, op: str) -> None:
        if not self._connected:
            raise HardwareFault(op.split(".")[0], "not connected")
        self._faults.check(op)


class ScriptedBase(_Dev):
    def __init__(self, clock: FakeClock, speed_m_s: float, faults: FaultPlan) -> None:
        super().__init__(faults)
        self.clock, self.speed, self.x = clock, speed_m_s, 0.0
        self.moves: list[float] = []

    def move_to(self, x_m: float) -> MoveResult:
        self._check("base.move_to")
        dt = abs(x_m - self.x) / self.speed
        self.clock.sleep(dt)
        self.x = float(x_m)
        self.moves.append(self.x)
        return MoveResult(self.x, dt)

    def pose_x(self) -> float:
        return self.x

    def stop(self) -> None:
        pass


class ScriptedPanTilt(_Dev):
    def __init__(self, clock: FakeClock, rig: Rig, faults: FaultPlan) -> None:
        super().__init__(faults)
        self.clock, self.rig = clock, rig
        self.pan = self.tilt = 0.0

    @property
    def limits_rad(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (self.rig.pan_limits_rad, self.rig.tilt_limits_rad)

    def command(self, pan_rad: float, tilt_rad: float) -> PanTiltCommand:
        self._check("pan_tilt.command")
        p, t = self.rig.clamp_pan_tilt(pan_rad, tilt_rad)
        dt = max(abs(p - self.pan), abs(t - self.tilt)) / self.rig.slew_rad_s
        self.clock.sleep(dt)
        self.pan, self.tilt = p, t
        return PanTiltCommand(pan_rad, tilt_rad, p, t, dt)

    def read(self) -> tuple[float, float]:
        return (self.pan, self.tilt)


class ScriptedLights(_Dev):
    def __init__(self, faults: FaultPlan) -> None:
        super().__init__(faults)
        self.flood = False
        self.inspection = False
        self.log: list[tuple[str, bool]] = []

    def set_flood(self, on: bool) -> None:
        self._check("lights.set_flood")
        self.flood = on
        self.log.append(("flood", on))

    def set_inspection(self, on: bool, level: float = 1.0) -> None:
        self._check("lights.set_inspection")
        self.inspection = on
        self.log.append(("inspection", on))

    def all_off(self) -> None:
        self.flood = self.inspection = False


class CylinderCamera1(_Dev):
    """Camera-1 inside an ideal cylinder: exact depth of the wall, a flat grey image."""

    def __init__(
        self,
        clock: FakeClock,
        rig: Rig,
        base: ScriptedBase,
        circle: CulvertCircle,
        camera: PinholeCamera,
        faults: FaultPlan,
    ) -> None:
        super().__init__(faults)
        self.clock, self.rig, self.base, self.circle, self._camera = (
            clock,
            rig,
            base,
            circle,
            camera,
        )

    @property
    def camera(self) -> PinholeCamera:
        return self._camera

    def capture(self) -> Camera1Frame:
        self._check("camera1.capture")
        cam = self._camera
        T = self.rig.T_S_C1(self.base.x)
        uv = cam.pixel_grid()
        depth = (
            ray_cylinder_depth(uv, cam, T, self.circle)
            .reshape(cam.height, cam.width)
            .astype(np.float32)
        )
        rgb = np.full((cam.height, cam.width, 3), 110, dtype=np.uint8)
        return Camera1Frame(rgb, depth, cam, T, self.base.x, self.clock.now(), None)


class ScriptedCamera2(_Dev):
    def __init__(
        self,
        clock: FakeClock,
        rig: Rig,
        base: ScriptedBase,
        pan_tilt: ScriptedPanTilt,
        camera: PinholeCamera,
        faults: FaultPlan,
    ) -> None:
        super().__init__(faults)
        self.clock, self.rig, self.base, self.pt, self._camera = clock, rig, base, pan_tilt, camera
        self.captures: list[tuple[float, float, float]] = []

    @property
    def camera(self) -> PinholeCamera:
        return self._camera

    def capture(self) -> Camera2Frame:
        self._check("camera2.capture")
        cam = self._camera
        x, p, t = self.base.x, self.pt.pan, self.pt.tilt
        self.captures.append((x, p, t))
        # The pose is written into the pixels, so each close-up has its own sha256.
        v = int(abs(hash((round(x, 4), round(p, 4), round(t, 4)))) % 200) + 20
        rgb = np.full((cam.height, cam.width, 3), v, dtype=np.uint8)
        return Camera2Frame(rgb, cam, p, t, x, self.rig.T_S_C2(p, t, x), self.clock.now(), None)


def scripted_robot(
    rig: Rig,
    circle: CulvertCircle = CulvertCircle(0.6, 0.0, 0.0),
    *,
    faults: FaultPlan | None = None,
    camera1_size: tuple[int, int] = (160, 90),
    camera2_size: tuple[int, int] = (64, 48),
    clock: FakeClock | None = None,
) -> Robot:
    """A robot inside an ideal cylinder with a fake clock and small cameras."""
    clock = clock or FakeClock()
    faults = faults or FaultPlan()
    base = ScriptedBase(clock, rig.base_speed_m_s, faults)
    pt = ScriptedPanTilt(clock, rig, faults)
    cam1 = CylinderCamera1(clock, rig, base, circle, rig.camera1.scaled(*camera1_size), faults)
    cam2 = ScriptedCamera2(clock, rig, base, pt, rig.camera2.scaled(*camera2_size), faults)
    return Robot(
        base=base,
        pan_tilt=pt,
        camera1=cam1,
        camera2=cam2,
        lights=ScriptedLights(faults),
        clock=clock,
    )


# -- proposers and assessors ---------------------------------------------------------------------


def patch_box(
    frame: Camera1Frame, patch: Extent, circle: CulvertCircle, *, n: int = 7
) -> tuple[float, float, float, float] | None:
    """The normalised box of a wall patch in a frame, or None when it is not (wholly) seen."""
    xs = np.linspace(patch.x_min_m, patch.x_max_m, n)
    angs = np.linspace(patch.angle_start_rad, patch.angle_end_rad, n)
    X, A = np.meshgrid(xs, angs)
    p_S = wall_point(X.ravel(), A.ravel(), circle)
    p_C = apply_transform(invert_transform(frame.T_S_C1), p_S)
    uv, z = frame.camera.project(p_C)
    if not np.all(z > 0.3) or not np.all(frame.camera.in_image(uv)):
        return None
    if np.max(z) > 9.0:  # too far to be a credible proposal
        return None
    W, H = frame.camera.width, frame.camera.height
    return (
        float(uv[:, 0].min() / W),
        float(uv[:, 1].min() / H),
        float(uv[:, 0].max() / W),
        float(uv[:, 1].max() / H),
    )


class PatchProposer:
    """Proposes the given wall patches wherever a frame sees them wholly; optionally fails
    on chosen calls. ``latency_s`` is the modelled latency it reports."""

    def __init__(
        self,
        patches: Sequence[Extent],
        circle: CulvertCircle,
        *,
        latency_s: float = 45.0,
        fail_calls: Callable[[int, Camera1Frame], bool] | None = None,
        name: str = "scripted",
    ) -> None:
        self.patches, self.circle, self.latency_s = list(patches), circle, latency_s
        self.fail_calls = fail_calls
        self.name = name
        self.calls = 0

    def propose(self, frame: Camera1Frame) -> ProposalResult:
        self.calls += 1
        if self.fail_calls is not None and self.fail_calls(self.calls, frame):
            return ProposalResult(
                self.name,
                "script",
                "scripted-v1",
                "xyxy01",
                failure=VlmFailure("timeout", "scripted timeout"),
                latency_s=self.latency_s,
            )
        boxes = [
            (i, b)
            for i, p in enumerate(self.patches)
            if (b := patch_box(frame, p, self.circle)) is not None
        ]
        total = max(len(boxes), 1)
        rois = tuple(
            RoiProposal(b, f"patch {i}", 1.0 / total, 0.8, None, (), {"patch": i}) for i, b in boxes
        )
        return ProposalResult(
            self.name,
            "script",
            "scripted-v1",
            "xyxy01",
            rois,
            raw=f"{len(rois)} patches",
            latency_s=self.latency_s,
        )


class FailingProposer:
    """A VLM that fails every call (a dead link)."""

    name = "failing"

    def __init__(self, kind: str = "connection", latency_s: float = 30.0) -> None:
        self.kind, self.latency_s = kind, latency_s
        self.calls = 0

    def propose(self, frame: Camera1Frame) -> ProposalResult:
        self.calls += 1
        return ProposalResult(
            self.name,
            None,
            None,
            None,
            failure=VlmFailure(self.kind, "link down"),  # type: ignore[arg-type]
            latency_s=self.latency_s,
        )


class ScriptedAssessor:
    """Confirms everything it is shown (or fails, for chosen ROI ids)."""

    def __init__(
        self,
        *,
        label: str = "Confirmed",
        latency_s: float = 40.0,
        fail_ids: Sequence[str] = (),
        name: str = "scripted",
    ) -> None:
        self.label, self.latency_s, self.fail_ids, self.name = label, latency_s, set(fail_ids), name
        self.calls: list[str] = []
        #: per ROI id: the close-ups it was shown and the mosaic (a tiled ROI's), if any
        self.shown: dict[str, tuple[int, WallMosaic | None]] = {}

    def assess(
        self,
        hypothesis: RoiProposal,
        closeups: list[Camera2Frame],
        frame: Camera1Frame | None = None,
        mosaic: WallMosaic | None = None,
    ) -> AssessmentResult:
        rid = str(hypothesis.extra.get("roi_id", "?"))
        self.calls.append(rid)
        self.shown[rid] = (len(closeups), mosaic)
        if rid in self.fail_ids:
            return AssessmentResult(
                self.name,
                "script",
                "assess-v1",
                None,
                "",
                failure=VlmFailure("server", "scripted 500"),
                latency_s=self.latency_s,
            )
        return AssessmentResult(
            self.name,
            "script",
            "assess-v1",
            self.label,  # type: ignore[arg-type]
            f"{len(closeups)} close-up(s) of {hypothesis.rationale}",
            latency_s=self.latency_s,
        )
