"""What a Spot's robot state says, read from the SDK's protobuf messages (``bosdyn-api``):
the body's pose in odom, faults and E-Stops in the words an operator acts on, motor power and
battery. Functions of the message only: no calls to the robot, no state of ours."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.robots.spot_sdk.frames import SE2

DEVICE = "base"


@dataclass(frozen=True)
class StateFault:
    """A fault the robot state reports: ``message`` for the operator, and whether it is a
    power fault (motor power must then be cut at once, not powered off safely)."""

    message: str
    power_fault: bool = False


def odom_T_body(state: Any) -> SE2:
    """The gravity-aligned body in odom, from the state's transforms snapshot."""
    from bosdyn.client.frame_helpers import (
        GRAV_ALIGNED_BODY_FRAME_NAME,
        ODOM_FRAME_NAME,
        get_se2_a_tform_b,
    )

    T = get_se2_a_tform_b(
        state.kinematic_state.transforms_snapshot, ODOM_FRAME_NAME, GRAV_ALIGNED_BODY_FRAME_NAME
    )
    if T is None:
        raise HardwareFault(DEVICE, "the robot state has no odom -> body transform")
    return SE2(float(T.x), float(T.y), float(T.angle))


def estops_engaged(state: Any) -> tuple[str, ...]:
    """The names of the E-Stops asserting a stop."""
    from bosdyn.api import robot_state_pb2

    return tuple(
        e.name for e in state.estop_states if e.state == robot_state_pb2.EStopState.STATE_ESTOPPED
    )


def critical_faults(state: Any) -> list[Any]:
    from bosdyn.api import robot_state_pb2

    return [
        f
        for f in state.system_fault_state.faults
        if f.severity == robot_state_pb2.SystemFault.SEVERITY_CRITICAL
    ]


def state_fault(state: Any) -> StateFault | None:
    """The first fault that stops a mission (E-Stop, power fault, behaviour fault), worded
    with what to do about it; None when the state shows none."""
    from bosdyn.api import robot_state_pb2

    engaged = estops_engaged(state)
    if engaged:
        return StateFault(
            f"E-Stop engaged ({', '.join(engaged)}): the motors are cut; release the E-Stop, "
            "then resume the mission (--resume)"
        )
    crit = [f.error_message or f.name for f in critical_faults(state)]
    if motor_error(state) or crit:
        detail = "; ".join(crit) or state.power_state.motor_power_error_message or "motor power"
        return StateFault(
            f"power fault ({detail}): motor power is cut; have the robot checked before "
            "resuming the mission (--resume)",
            power_fault=True,
        )
    if state.behavior_fault_state.faults:
        f = state.behavior_fault_state.faults[0]
        cause = robot_state_pb2.BehaviorFault.Cause.Name(f.cause)
        clear = robot_state_pb2.BehaviorFault.Status.Name(f.status)
        return StateFault(
            f"robot fault ({cause}, {clear}): the robot fell or could not keep its stance; "
            "check it, clear the fault on the tablet and resume the mission (--resume)"
        )
    return None


def fault_list(state: Any) -> tuple[str, ...]:
    """Every critical system fault and behaviour fault, one line each (for ``spot check``)."""
    from bosdyn.api import robot_state_pb2

    return tuple(f"{f.name}: {f.error_message}" for f in critical_faults(state)) + tuple(
        f"behavior fault {robot_state_pb2.BehaviorFault.Cause.Name(f.cause)}"
        for f in state.behavior_fault_state.faults
    )


def motor_name(state: Any) -> str:
    from bosdyn.api import robot_state_pb2

    return {
        robot_state_pb2.PowerState.STATE_OFF: "off",
        robot_state_pb2.PowerState.STATE_ON: "on",
        robot_state_pb2.PowerState.STATE_POWERING_ON: "powering_on",
        robot_state_pb2.PowerState.STATE_POWERING_OFF: "powering_off",
        robot_state_pb2.PowerState.STATE_ERROR: "error",
    }.get(state.power_state.motor_power_state, "unknown")


def motors_on(state: Any) -> bool:
    return motor_name(state) == "on"


def motor_error(state: Any) -> bool:
    return motor_name(state) == "error"


def battery(state: Any) -> float | None:
    for b in state.battery_states:
        if b.HasField("charge_percentage"):
            return float(b.charge_percentage.value)
    if state.power_state.HasField("locomotion_charge_percentage"):
        return float(state.power_state.locomotion_charge_percentage.value)
    return None


def active_endpoints(status: Any, not_named: str | None = None) -> list[Any]:
    """Endpoints of an E-Stop status that are checking in within their timeout (but those
    named ``not_named``)."""
    out = []
    for e in status.endpoints:
        if not_named is not None and e.endpoint.name == not_named:
            continue
        since = e.time_since_valid_response.seconds + e.time_since_valid_response.nanos * 1e-9
        timeout = e.endpoint.timeout.seconds + e.endpoint.timeout.nanos * 1e-9
        if e.time_since_valid_response.ByteSize() and since <= timeout:
            out.append(e)
    return out


def owner_name(owner: Any) -> str:
    if owner is None:
        return "another client"
    parts = [p for p in (getattr(owner, "client_name", ""), getattr(owner, "user_name", "")) if p]
    return " / ".join(parts) or "another client"


def lease_message(exc: BaseException) -> str:
    owner = None
    res = getattr(exc, "lease_use_result", None)
    if res is not None and res.HasField("owner"):
        owner = owner_name(res.owner)
    who = f" ({owner} took it)" if owner else ""
    return (
        f"the body lease was lost{who}: the robot no longer takes our commands; get the lease "
        "back (take_lease: true or on the tablet) and resume the mission (--resume)"
    )
