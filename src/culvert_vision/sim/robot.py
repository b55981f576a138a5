"""The simulated robot: the hardware interfaces of :mod:`culvert_vision.mission.hardware`
backed by a :class:`~culvert_vision.sim.render.SceneRenderer`, on a simulated clock.

* :class:`SimClock` only advances: by the durations of moves, slews, captures and whatever the
  mission sleeps (settle pauses, modelled VLM latency).
* :class:`SimBase` walks along x at the rig's speed. Odometry drifts: the true position is
  ``x_odo + drift(x_odo)``, with ``drift`` a seeded random walk along the culvert (a function of
  position, so a resumed mission sees exactly what an uninterrupted one saw). Frames report the
  odometry pose, as on a robot; they are rendered from the true pose.
* :class:`SimPanTilt` clamps into the rig's limits (a pure clamp; the command reports what was
  actually commanded) and slews at the rig's rate. The settle pause with the inspection light
  on is the controller's ``clock.sleep(rig.settle_s)``, not part of the slew.
* :class:`SimLights`: the flood and the dimmable inspection light; cameras render with what is
  on (all off: a nearly black frame, as in the culvert).
* The cameras render from whatever base and pan-tilt they are given: with a
  :class:`SimBase` from its true (drifted) pose, with any other base (a real robot's, a
  stand-in's) from that base's odometry; with lights other than :class:`SimLights` the scene is
  lit as with every light on.
* Captures are deterministic for a seed and a pose: their noise is drawn from
  ``rng_for(seed, "camera1", round(x, 4))`` (camera-2 adds pan and tilt).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from culvert_vision.core.observation import Camera1Frame, Camera2Frame
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import (
    AxialBase,
    Clock,
    FlagDevice,
    HardwareFault,
    Lights,
    MoveResult,
    PanTilt,
    PanTiltCommand,
    Robot,
    SimulatedClock,
)
from culvert_vision.seeding import rng_for
from culvert_vision.sim.render import (
    DepthModel,
    LightState,
    RenderResult,
    SceneRenderer,
)
from culvert_vision.sim.scene import Scene

#: Flood light position relative to the gimbal centre (body axes): front of the robot, below.
FLOOD_G = np.array([0.25, 0.0, -0.12])


class SimClock(SimulatedClock):
    """Simulated mission time; ``sleep`` advances it at once."""

    advance = SimulatedClock.sleep


@dataclass(frozen=True)
class SimOptions:
    """Knobs of the simulated robot (``make_sim_robot(..., **options)``)."""

    start_x_m: float = 0.0
    odometry_drift_per_m: float = 0.004  # std of the odometry random walk per metre travelled
    stop_error_m: float = 0.005  # std of where the base stops around its target (odometry)
    gait_overhead_s: float = 1.0  # start/stop of the legged gait per move
    mech_settle_s: float = 0.2  # after a slew, before the gimbal reads still
    camera1_capture_s: float = 0.1
    camera2_capture_s: float = 0.3
    sensor_noise: bool = True
    depth_noise: bool = True
    depth_k_per_m: float = 0.0025
    x_limits_m: tuple[float, float] | None = None  # default: (-1, length + 1)
    #: The base's battery: None reports no charge (as before); else the charge at the start, in
    #: percent, draining linearly with mission time (Spot walks about 90 min on a charge).
    battery_start_percent: float | None = None
    battery_drain_percent_per_min: float = 1.1
    #: A stuck foot (tests of the slip check): the base cannot get past this odometry x.
    stuck_at_m: float | None = None
    #: Inject faults for tests: device name ('base', 'pan_tilt', 'camera1', 'camera2',
    #: 'lights') -> raise HardwareFault on that call number (1 = first call).
    fault_on_call: Mapping[str, int] | None = None


class _Faults:
    def __init__(self, spec: Mapping[str, int] | None) -> None:
        self.spec = dict(spec or {})
        self.calls: dict[str, int] = {}

    def check(self, device: str) -> None:
        n = self.calls.get(device, 0) + 1
        self.calls[device] = n
        if self.spec.get(device) == n:
            raise HardwareFault(device, f"simulated fault on call {n}")


class _DeviceBase(FlagDevice):
    name = "device"

    def _require(self) -> None:
        if not self._connected:
            raise HardwareFault(self.name, "not connected: call connect() first")


class SimBase(_DeviceBase):
    name = "base"

    def __init__(
        self, scene: Scene, rig: Rig, clock: Clock, seed: int, opts: SimOptions, faults: _Faults
    ) -> None:
        super().__init__()
        self.scene, self.rig, self.clock, self.seed, self.opts, self.faults = (
            scene,
            rig,
            clock,
            seed,
            opts,
            faults,
        )
        self._x_odo = float(opts.start_x_m)
        n = int(np.ceil(scene.length_m)) + 4
        steps = (
            rng_for(seed, "sim", "odometry-drift").standard_normal(n) * opts.odometry_drift_per_m
        )
        self._drift_x = np.arange(n, dtype=np.float64) - 1.0
        walk = np.cumsum(steps)
        self._drift = walk - walk[1]  # zero drift at x = 0
        lim = opts.x_limits_m or (-1.0, scene.length_m + 1.0)
        self.x_limits_m = (float(lim[0]), float(lim[1]))

    def drift(self, x_odo: float) -> float:
        """True minus odometry position at odometry position ``x_odo`` (m): the random walk,
        plus the scene's start offset and scale error (``robot.odometry_offset_m``: truly at
        offset while odometry reads 0; ``odometry_scale_error``: odometry reads that much long).
        """
        rc = self.scene.config.robot
        walked = x_odo / (1.0 + rc.odometry_scale_error) - x_odo
        return float(np.interp(x_odo, self._drift_x, self._drift)) + rc.odometry_offset_m + walked

    @property
    def true_x(self) -> float:
        return self._x_odo + self.drift(self._x_odo)

    def move_to(self, x_m: float) -> MoveResult:
        return self._walk(x_m, stop=True)

    def walk_through(self, x_m: float) -> MoveResult:
        """Walk on through ``x_m`` without stopping (a frame taken on the move): no gait
        start and stop."""
        return self._walk(x_m, stop=False)

    def _walk(self, x_m: float, *, stop: bool) -> MoveResult:
        self._require()
        self.faults.check(self.name)
        if not np.isfinite(x_m):
            raise HardwareFault(self.name, f"target x must be finite, got {x_m}")
        lo, hi = self.x_limits_m
        if not lo <= x_m <= hi:
            raise HardwareFault(
                self.name, f"target x = {x_m:.3f} m is outside the culvert ({lo} to {hi} m)"
            )
        # Where the base is when odometry says x_m: the same error whether it stops there or
        # triggers a frame as it passes (the trigger's latency at walking speed).
        err = (
            float(rng_for(self.seed, "base-stop", round(float(x_m), 4)).standard_normal())
            * self.opts.stop_error_m
        )
        dist = abs(x_m - self._x_odo)
        overhead = self.opts.gait_overhead_s if stop else 0.0
        duration = 0.0 if dist < 1e-9 else dist / self.rig.base_speed_m_s + overhead
        self.clock.sleep(duration)
        self._x_odo = float(x_m + err) if dist >= 1e-9 else self._x_odo
        stuck = self.opts.stuck_at_m
        if stuck is not None and x_m > stuck:  # walked on the spot: odometry shows it
            self._x_odo = min(self._x_odo, max(float(stuck), self._x_odo - dist))
        return MoveResult(x_m=self._x_odo, duration_s=duration)

    def battery_percent(self) -> float | None:
        start = self.opts.battery_start_percent
        if start is None:
            return None
        used = self.opts.battery_drain_percent_per_min * self.clock.now() / 60.0
        return max(0.0, float(start) - used)

    def pose_x(self) -> float:
        return self._x_odo

    def stop(self) -> None:
        """Moves complete atomically in simulation, so there is nothing in flight to stop."""


class SimPanTilt(_DeviceBase):
    name = "pan_tilt"

    def __init__(self, rig: Rig, clock: Clock, opts: SimOptions, faults: _Faults) -> None:
        super().__init__()
        self.rig, self.clock, self.opts, self.faults = rig, clock, opts, faults
        self._pan = 0.0
        self._tilt = 0.0
        self._aimed: tuple[float, float, float] | None = None  # pan, tilt, mission time there

    @property
    def limits_rad(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (tuple(self.rig.pan_limits_rad), tuple(self.rig.tilt_limits_rad))  # type: ignore[return-value]

    def _target(self, pan_rad: float, tilt_rad: float) -> tuple[float, float, float]:
        """The clamped pose and how long the slew to it takes (s)."""
        if not (np.isfinite(pan_rad) and np.isfinite(tilt_rad)):
            raise HardwareFault(
                self.name, f"pan and tilt must be finite, got ({pan_rad}, {tilt_rad})"
            )
        pan, tilt = self.rig.clamp_pan_tilt(pan_rad, tilt_rad)
        swing = max(abs(pan - self._pan), abs(tilt - self._tilt))
        duration = swing / self.rig.slew_rad_s + (self.opts.mech_settle_s if swing > 0 else 0.0)
        return pan, tilt, duration

    def aim(self, pan_rad: float, tilt_rad: float) -> None:
        """Start the slew and return at once (the base walks meanwhile)."""
        self._require()
        pan, tilt, duration = self._target(pan_rad, tilt_rad)
        self._aimed = (pan, tilt, self.clock.now() + duration)

    def command(self, pan_rad: float, tilt_rad: float) -> PanTiltCommand:
        self._require()
        self.faults.check(self.name)
        pan, tilt, duration = self._target(pan_rad, tilt_rad)
        aimed, self._aimed = self._aimed, None
        if aimed is not None and (aimed[0], aimed[1]) == (pan, tilt):
            duration = max(0.0, aimed[2] - self.clock.now())  # what is left of that slew
        self.clock.sleep(duration)
        self._pan, self._tilt = pan, tilt
        return PanTiltCommand(float(pan_rad), float(tilt_rad), pan, tilt, duration)

    def read(self) -> tuple[float, float]:
        return (self._pan, self._tilt)


class SimLights(_DeviceBase):
    name = "lights"

    def __init__(self, faults: _Faults) -> None:
        super().__init__()
        self.faults = faults
        self.flood = False
        self.inspection = 0.0

    def set_flood(self, on: bool) -> None:
        self._require()
        self.faults.check(self.name)
        self.flood = bool(on)

    def set_inspection(self, on: bool, level: float = 1.0) -> None:
        self._require()
        self.faults.check(self.name)
        if not 0.0 <= level <= 1.0:
            raise ValueError(f"inspection light level must be in [0, 1], got {level}")
        self.inspection = float(level) if on else 0.0

    def all_off(self) -> None:
        self.flood = False
        self.inspection = 0.0

    @property
    def state(self) -> LightState:
        return LightState(self.flood, self.inspection)


def true_x(base: AxialBase, x_odo: float) -> float:
    """Where the robot truly is with odometry at ``x_odo``: the simulated base knows its drift;
    any other base's odometry is taken as the truth (there is no other)."""
    return x_odo + base.drift(x_odo) if isinstance(base, SimBase) else float(x_odo)


def light_state(lights: Lights) -> LightState:
    """What lights a simulated camera renders with: the simulated lights' state, or every light
    on for lights the simulator cannot see (a real robot's)."""
    return lights.state if isinstance(lights, SimLights) else LightState(True, 1.0)


def _truth(res: RenderResult, scene: Scene, extra: dict[str, Any]) -> dict[str, Any]:
    counts = np.bincount(res.mask.ravel(), minlength=len(scene.defects) + 1)
    return {
        "defect_mask": res.mask,
        "defect_ids": [d.id for d in scene.defects],
        "pixel_counts": {
            scene.defects[i - 1].id: int(c) for i, c in enumerate(counts) if i > 0 and c > 0
        },
        "surface": res.surface,  # 0 none, 1 wall, 2 water, 3 defect on the water
        "scene": scene.name,
        **extra,
    }


class SimCamera1(_DeviceBase):
    name = "camera1"

    def __init__(
        self,
        renderer: SceneRenderer,
        rig: Rig,
        base: AxialBase,
        lights: Lights,
        clock: Clock,
        seed: int,
        opts: SimOptions,
        faults: _Faults,
    ) -> None:
        super().__init__()
        self.renderer, self.rig, self.base, self.lights, self.clock = (
            renderer,
            rig,
            base,
            lights,
            clock,
        )
        self.seed, self.opts, self.faults = seed, opts, faults
        self.depth_model = DepthModel(k_per_m=opts.depth_k_per_m, range_m=rig.depth_range_m)

    @property
    def camera(self) -> PinholeCamera:
        return self.rig.camera1

    def render_at(self, x_odo: float) -> tuple[RenderResult, float]:
        """Render what camera-1 sees with odometry at ``x_odo`` (and the lights as they are)."""
        x_true = true_x(self.base, x_odo)
        key = ("camera1", round(float(x_odo), 4)) if self.opts.sensor_noise else None
        res = self.renderer.render(
            self.rig.camera1,
            self.rig.T_S_C1(x_true),
            lights=light_state(self.lights),
            flood_S=FLOOD_G + np.array([x_true, 0.0, 0.0]),
            noise_key=key,
            with_depth=True,
            depth_model=self.depth_model if self.opts.depth_noise else _noiseless(self.depth_model),
        )
        return res, x_true

    def capture(self) -> Camera1Frame:
        self._require()
        self.faults.check(self.name)
        x_odo = self.base.pose_x()
        res, x_true = self.render_at(x_odo)
        self.clock.sleep(self.opts.camera1_capture_s)
        return Camera1Frame(
            rgb=res.rgb,
            depth=res.depth,
            camera=self.rig.camera1,
            T_S_C1=self.rig.T_S_C1(x_odo),
            x_m=x_odo,
            stamp_s=self.clock.now(),
            truth=_truth(
                res,
                self.renderer.scene,
                {"x_true_m": x_true, "lights": vars(light_state(self.lights))},
            ),
        )


def _noiseless(dm: DepthModel) -> DepthModel:
    return DepthModel(k_per_m=0.0, min_level=dm.min_level, range_m=dm.range_m, block_px=dm.block_px)


class SimCamera2(_DeviceBase):
    name = "camera2"

    def __init__(
        self,
        renderer: SceneRenderer,
        rig: Rig,
        base: AxialBase,
        pan_tilt: PanTilt,
        lights: Lights,
        clock: Clock,
        seed: int,
        opts: SimOptions,
        faults: _Faults,
    ) -> None:
        super().__init__()
        self.renderer, self.rig, self.base, self.pan_tilt = renderer, rig, base, pan_tilt
        self.lights, self.clock, self.seed, self.opts, self.faults = (
            lights,
            clock,
            seed,
            opts,
            faults,
        )

    @property
    def camera(self) -> PinholeCamera:
        return self.rig.camera2

    def render_at(self, pan: float, tilt: float, x_odo: float) -> tuple[RenderResult, float]:
        x_true = true_x(self.base, x_odo)
        T = self.rig.T_S_C2(pan, tilt, x_true)
        key = (
            ("camera2", round(float(x_odo), 4), round(float(pan), 5), round(float(tilt), 5))
            if self.opts.sensor_noise
            else None
        )
        res = self.renderer.render(
            self.rig.camera2,
            T,
            lights=light_state(self.lights),
            flood_S=FLOOD_G + np.array([x_true, 0.0, 0.0]),
            inspection_S=T[:3, 3],
            inspection_dir_S=T[:3, 2],
            noise_key=key,
        )
        return res, x_true

    def capture(self) -> Camera2Frame:
        self._require()
        self.faults.check(self.name)
        pan, tilt = self.pan_tilt.read()
        x_odo = self.base.pose_x()
        res, x_true = self.render_at(pan, tilt, x_odo)
        self.clock.sleep(self.opts.camera2_capture_s)
        return Camera2Frame(
            rgb=res.rgb,
            camera=self.rig.camera2,
            pan_rad=pan,
            tilt_rad=tilt,
            x_m=x_odo,
            T_S_C2=self.rig.T_S_C2(pan, tilt, x_odo),
            stamp_s=self.clock.now(),
            truth=_truth(
                res,
                self.renderer.scene,
                {"x_true_m": x_true, "lights": vars(light_state(self.lights))},
            ),
        )


def sim_options(**options: Any) -> SimOptions:
    """:class:`SimOptions` from keyword options; an unknown one is an error listing them."""
    try:
        return SimOptions(**options)
    except TypeError as exc:
        allowed = ", ".join(SimOptions.__dataclass_fields__)
        raise ValueError(f"simulated robot: {exc}; allowed options: {allowed}") from None


@dataclass
class SimWorld:
    """What the simulated devices of one robot share: the scene's renderer, the clock, the
    seed, the options and the fault injector. Each device is made from it by role."""

    scene: Scene
    rig: Rig
    clock: Clock
    seed: int
    opts: SimOptions
    renderer: SceneRenderer
    faults: _Faults

    @classmethod
    def create(
        cls, scene: Scene, rig: Rig, seed: int, opts: SimOptions, clock: Clock | None = None
    ) -> SimWorld:
        clock = SimClock() if clock is None else clock
        renderer = SceneRenderer(scene, seed)
        return cls(scene, rig, clock, seed, opts, renderer, _Faults(opts.fault_on_call))

    def base(self) -> SimBase:
        return SimBase(self.scene, self.rig, self.clock, self.seed, self.opts, self.faults)

    def pan_tilt(self) -> SimPanTilt:
        return SimPanTilt(self.rig, self.clock, self.opts, self.faults)

    def lights(self) -> SimLights:
        return SimLights(self.faults)

    def camera1(self, base: AxialBase, lights: Lights) -> SimCamera1:
        args = (self.renderer, self.rig, base, lights, self.clock, self.seed, self.opts)
        return SimCamera1(*args, self.faults)

    def camera2(self, base: AxialBase, pan_tilt: PanTilt, lights: Lights) -> SimCamera2:
        args = (self.renderer, self.rig, base, pan_tilt, lights, self.clock, self.seed)
        return SimCamera2(*args, self.opts, self.faults)


def make_sim_robot(scene: Scene, rig: Rig, seed: int = 0, **options: Any) -> Robot:
    """A simulated robot in ``scene`` with the cameras and limits of ``rig``.

    Options are the fields of :class:`SimOptions` (e.g. ``start_x_m``, ``sensor_noise``,
    ``odometry_drift_per_m``, ``fault_on_call={"camera2": 2}``). The robot's clock is a
    :class:`SimClock`; its devices need ``robot.connect()`` before use. (A mission builds
    its robot per device role from a robot profile instead: :mod:`culvert_vision.app`.)
    """
    world = SimWorld.create(scene, rig, seed, sim_options(**options))
    base, pan_tilt, lights = world.base(), world.pan_tilt(), world.lights()
    return Robot(
        base=base,
        pan_tilt=pan_tilt,
        camera1=world.camera1(base, lights),
        camera2=world.camera2(base, pan_tilt, lights),
        lights=lights,
        clock=world.clock,
    )
