"""Hardware interfaces of the inspection robot (LeRobot style: abstract devices with swappable
simulated, ROS 2 and recorded backends).

Every device has the same life cycle: construct it with its config, ``connect()`` it to the
hardware or simulator, use it, ``disconnect()``. Calls that move things block until the motion
is done *on the device's clock* (a simulator advances its simulated clock instead of sleeping)
and return what was actually done. A device that cannot do what it is asked raises
:class:`HardwareFault`; the controller then stops, makes everything safe and persists.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from culvert_vision.core.observation import Camera1Frame, Camera2Frame
from culvert_vision.geometry.camera import PinholeCamera


class HardwareFault(RuntimeError):
    """A device failed (e-stop, lost comms, motor fault, camera timeout). ``device`` names it."""

    def __init__(self, device: str, message: str) -> None:
        super().__init__(f"{device}: {message}")
        self.device = device


class Clock(Protocol):
    """Mission time. Real robots use wall time; the simulator advances a simulated clock."""

    def now(self) -> float:
        """Seconds since the clock's epoch."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass (a simulated clock just advances)."""
        ...


class SimulatedClock:
    """A clock that never waits: ``sleep`` advances it at once (simulators, test doubles)."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError(f"cannot sleep a negative time ({seconds} s)")
        self._t += float(seconds)


class WallClock:
    """Wall time (a real robot): ``now`` from ``time.monotonic``, ``sleep`` really sleeps."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError(f"cannot sleep a negative time ({seconds} s)")
        time.sleep(seconds)


@runtime_checkable
class Device(Protocol):
    def connect(self) -> None: ...

    def disconnect(self) -> None: ...

    @property
    def is_connected(self) -> bool: ...


class FlagDevice:
    """The life cycle of a device with no link to open (simulated, scripted or fake): connect
    and disconnect only set a flag, for subclasses to check."""

    def __init__(self) -> None:
        self._connected = False

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected


@dataclass(frozen=True)
class MoveResult:
    """Outcome of an axial move: where odometry says the robot is, and how long it took."""

    x_m: float
    duration_s: float


class AxialBase(Device, Protocol):
    """The legged base, constrained to move along the culvert axis (+x_S)."""

    def move_to(self, x_m: float) -> MoveResult:
        """Walk to axial position ``x_m`` (CCF) and stop; blocks until there."""
        ...

    def pose_x(self) -> float:
        """Current axial position from odometry, republished into the CCF."""
        ...

    def stop(self) -> None:
        """Stop at once (safe state)."""
        ...


@runtime_checkable
class AimsAhead(Protocol):
    """A gimbal that starts a slew and returns at once, so that it turns while the base walks;
    the next ``command`` to that pose waits only for what is left of the slew."""

    def aim(self, pan_rad: float, tilt_rad: float) -> None: ...


@runtime_checkable
class WalksThrough(Protocol):
    """A base that can walk through ``x_m`` without stopping there (a camera-1 frame taken
    on the move); it keeps walking until the next command."""

    def walk_through(self, x_m: float) -> MoveResult: ...


@runtime_checkable
class BatteryReporting(Protocol):
    """A base that knows its charge (a real robot's state; the simulator when configured)."""

    def battery_percent(self) -> float | None:
        """State of charge in percent, or None when it cannot be read now."""
        ...


@runtime_checkable
class ReportsTeardown(Protocol):
    """A device whose release is best effort (a real robot's lease, E-Stop endpoint, link) and
    that says which of its release steps failed, so the mission can journal it."""

    def teardown_failures(self) -> list[str]:
        """The release steps of the last ``disconnect()`` that failed, described."""
        ...


@dataclass(frozen=True)
class PanTiltCommand:
    """What a pan-tilt was asked for and what it actually commanded after its clamp (rad)."""

    requested_pan_rad: float
    requested_tilt_rad: float
    pan_rad: float
    tilt_rad: float
    duration_s: float

    @property
    def clamped(self) -> bool:
        return (self.pan_rad, self.tilt_rad) != (self.requested_pan_rad, self.requested_tilt_rad)


class PanTilt(Device, Protocol):
    @property
    def limits_rad(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((pan_min, pan_max), (tilt_min, tilt_max))."""
        ...

    def command(self, pan_rad: float, tilt_rad: float) -> PanTiltCommand:
        """Move to (pan, tilt), clamped into the limits; blocks until there."""
        ...

    def read(self) -> tuple[float, float]:
        """Measured (pan, tilt) in rad."""
        ...


class Camera1(Device, Protocol):
    @property
    def camera(self) -> PinholeCamera: ...

    def capture(self) -> Camera1Frame:
        """RGB + registered depth at the robot's current pose."""
        ...


class Camera2(Device, Protocol):
    @property
    def camera(self) -> PinholeCamera: ...

    def capture(self) -> Camera2Frame:
        """A high-resolution close-up at the gimbal's current pose."""
        ...


class Lights(Device, Protocol):
    def set_flood(self, on: bool) -> None: ...

    def set_inspection(self, on: bool, level: float = 1.0) -> None:
        """The dimmable light beside camera-2; ``level`` in [0, 1]."""
        ...

    def all_off(self) -> None: ...


@dataclass
class Robot:
    """The devices a mission needs, bundled, with the clock they share. ``on_disconnect``
    runs after the devices are disconnected (shared resources they used: a ROS node, ...)."""

    base: AxialBase
    pan_tilt: PanTilt
    camera1: Camera1
    camera2: Camera2
    lights: Lights
    clock: Clock
    on_disconnect: list[Callable[[], None]] = field(default_factory=list)

    def devices(self) -> list[Device]:
        return [self.base, self.pan_tilt, self.camera1, self.camera2, self.lights]

    def connect(self) -> None:
        for d in self.devices():
            d.connect()

    def disconnect(self) -> list[str]:
        """Disconnect every device, then run ``on_disconnect``. Returns what failed on the
        way ("device: step failed: cause"), for the journal; releasing always finishes."""
        problems: list[str] = []
        for d in self.devices():
            if d.is_connected:
                try:
                    d.disconnect()
                except Exception as exc:  # the other devices must still be released
                    problems.append(f"{_device_name(d)}: disconnect failed: {exc!r}")
            if isinstance(d, ReportsTeardown):
                problems.extend(f"{_device_name(d)}: {p}" for p in d.teardown_failures())
        for fn in self.on_disconnect:
            try:
                fn()
            except Exception as exc:
                problems.append(f"{getattr(fn, '__qualname__', 'on_disconnect')}: {exc!r}")
        return problems

    def safe_state(self) -> None:
        """Stop the base and switch the lights off; never raises (best effort on a fault)."""
        for fn in (self.base.stop, self.lights.all_off):
            with contextlib.suppress(Exception):
                fn()


def _device_name(d: object) -> str:
    return str(getattr(d, "name", type(d).__name__))
