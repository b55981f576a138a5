"""A run folder as an MCAP file with Foxglove schemas, so a person can scrub a mission in
Foxglove without ROS: camera-1 frames and depth, close-ups, camera calibrations, the robot,
gimbal and camera poses as transforms, the culvert, ROIs, planned viewpoints and findings as 3D
scene entities, and every journal line as a log message.

Time axis: a message is logged at ``t0 + t_sim_s`` of the journal line it comes from, where
``t0`` is the wall time of ``mission_start``. A simulated mission therefore plays back on its
simulated field clock (minutes), not the seconds it took to compute.

Frames (``frame_id``): ``culvert`` is the culvert frame S (CCF); ``gimbal`` is G at the robot's
axial position; ``camera1_optical`` and ``camera2_optical`` are the cameras' optical frames
(+z forward, +x right, +y down), all published as children of ``culvert`` from the poses the
journal recorded (``T_S_C1``, ``T_S_C2``).

Nothing here reads ROS; ``foxglove-sdk`` writes the file (``pip install 'culvert-vision[mcap]'``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.errors import UserError
from culvert_vision.runfolder import Entry, event_field

if TYPE_CHECKING:  # foxglove is an optional extra, imported where used
    from foxglove import messages as fm

#: Topics written, and what each holds (also the README's table).
TOPICS: dict[str, str] = {
    "/tf": "foxglove.FrameTransforms: gimbal and cameras in the culvert frame",
    "/camera1/image": "foxglove.CompressedImage (PNG as recorded): camera-1 colour",
    "/camera1/depth": "foxglove.RawImage 16UC1 (mm, 0 = no depth): camera-1 registered depth",
    "/camera1/calibration": "foxglove.CameraCalibration of camera-1",
    "/camera2/image": "foxglove.CompressedImage (PNG as recorded): close-ups",
    "/camera2/calibration": "foxglove.CameraCalibration of camera-2",
    "/gimbal/joint_states": "foxglove.JointStates: pan and tilt (rad) at each close-up",
    "/scene/culvert": "foxglove.SceneUpdate: the fitted culvert barrel",
    "/scene/rois": "foxglove.SceneUpdate: ROI outlines on the wall, per waypoint",
    "/scene/viewpoints": "foxglove.SceneUpdate: planned camera-2 viewpoints (arrows)",
    "/scene/findings": "foxglove.SceneUpdate: findings, coloured by assessment",
    "/mission/log": "foxglove.Log: one message per journal line",
}

LABEL_RGBA: dict[str, tuple[float, float, float, float]] = {
    "Confirmed": (0.86, 0.15, 0.15, 0.95),
    "Partially Confirmed": (0.95, 0.6, 0.1, 0.95),
    "Not Confirmed": (0.55, 0.55, 0.55, 0.8),
}
_UNASSESSED_RGBA = (0.2, 0.45, 0.9, 0.9)


class ExportError(UserError):
    """The run folder cannot be exported (missing files, an existing output)."""


@dataclass
class ExportSummary:
    """What was written: message counts per topic and the time span (ns since the epoch)."""

    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    notes: list[str] = field(default_factory=list)


# -- pure helpers (no I/O) -------------------------------------------------------------------
def check_transform(T: Any, name: str) -> NDArray[np.float64]:
    """``T`` as a (4, 4) homogeneous transform; ValueError naming ``name`` and the shape."""
    a = np.asarray(T, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected a finite (4, 4) transform, got shape {a.shape}")
    return a


def quaternion_xyzw(R: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a (3, 3) rotation matrix, w >= 0."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return float(x), float(y), float(z), float(w)


def ns_of(t0_wall_s: float, t_sim_s: float) -> int:
    """Log time in ns since the epoch of a journal line at ``t_sim_s``."""
    return round((t0_wall_s + max(0.0, float(t_sim_s))) * 1e9)


def intrinsics_K(cam: Any) -> list[float]:
    """Row-major 3x3 K of a pinhole camera (fx, fy, cx, cy attributes)."""
    return [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0]


# R_optical_arrow: Foxglove's arrow points along its pose's +x; an optical frame looks along +z.
_R_C_ARROW = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


# -- message builders ------------------------------------------------------------------------
def _ts(ns: int) -> fm.Timestamp:
    from foxglove import messages as m

    return m.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _pose(R: NDArray[np.float64], t: NDArray[np.float64]) -> fm.Pose:
    from foxglove import messages as m

    x, y, z, w = quaternion_xyzw(R)
    return m.Pose(
        position=m.Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        orientation=m.Quaternion(x=x, y=y, z=z, w=w),
    )


def _transform(ns: int, child: str, T_S_X: NDArray[np.float64]) -> fm.FrameTransform:
    from foxglove import messages as m

    x, y, z, w = quaternion_xyzw(T_S_X[:3, :3])
    t = T_S_X[:3, 3]
    return m.FrameTransform(
        timestamp=_ts(ns),
        parent_frame_id="culvert",
        child_frame_id=child,
        translation=m.Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        rotation=m.Quaternion(x=x, y=y, z=z, w=w),
    )


def _color(rgba: tuple[float, float, float, float]) -> fm.Color:
    from foxglove import messages as m

    return m.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _text(ns: int, p: NDArray[np.float64], text: str, rgba: tuple[float, ...]) -> fm.TextPrimitive:
    from foxglove import messages as m

    return m.TextPrimitive(
        pose=_pose(np.eye(3), p),
        billboard=True,
        font_size=14.0,
        scale_invariant=True,
        color=_color((rgba[0], rgba[1], rgba[2], 1.0)),
        text=text,
    )


def culvert_entity(
    ns: int, length_m: float, radius_m: float, centre_yz: tuple[float, float]
) -> fm.SceneEntity:
    """The barrel as a translucent cylinder along +x_S from the portal (x = 0)."""
    from foxglove import messages as m

    # A Foxglove cylinder's axis is its pose's +z: turn +z onto +x_S.
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    centre = np.array([0.5 * length_m, centre_yz[0], centre_yz[1]])
    d = 2.0 * radius_m
    return m.SceneEntity(
        timestamp=_ts(ns),
        frame_id="culvert",
        id="culvert",
        cylinders=[
            m.CylinderPrimitive(
                pose=_pose(R, centre),
                size=m.Vector3(x=d, y=d, z=length_m),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_color((0.6, 0.6, 0.6, 0.15)),
            )
        ],
        metadata=[
            m.KeyValuePair(key="radius_m", value=f"{radius_m:.4f}"),
            m.KeyValuePair(key="length_m", value=f"{length_m:.2f}"),
        ],
    )


def roi_entity(ns: int, roi: dict[str, Any]) -> fm.SceneEntity:
    """One ROI: its outline on the wall (a line loop) and its id, with the rationale."""
    from foxglove import messages as m

    rid = str(roi.get("id"))
    pts = np.asarray(roi.get("outline_S") or [], dtype=np.float64).reshape(-1, 3)
    lines = []
    if len(pts) >= 2 and np.all(np.isfinite(pts)):
        lines.append(
            m.LinePrimitive(
                type=m.LinePrimitiveLineType.LineLoop,
                pose=_pose(np.eye(3), np.zeros(3)),
                thickness=2.0,
                scale_invariant=True,
                points=[m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pts],
                color=_color(_UNASSESSED_RGBA),
            )
        )
    centre = roi.get("center_S")
    texts = []
    if centre is not None and np.all(np.isfinite(np.asarray(centre, dtype=float))):
        texts.append(_text(ns, np.asarray(centre, dtype=float), rid, _UNASSESSED_RGBA))
    hyp = roi.get("hypothesis") or {}
    return m.SceneEntity(
        timestamp=_ts(ns),
        frame_id="culvert",
        id=f"roi/{rid}",
        lines=lines,
        texts=texts,
        metadata=[
            m.KeyValuePair(key="rationale", value=str(hyp.get("rationale", ""))),
            m.KeyValuePair(key="confidence", value=str(hyp.get("confidence", ""))),
        ],
    )


def viewpoint_entity(ns: int, vp: dict[str, Any], T_S_C2: NDArray[np.float64]) -> fm.SceneEntity:
    """A planned camera-2 viewpoint as an arrow along the camera's optical axis."""
    from foxglove import messages as m

    R = T_S_C2[:3, :3] @ _R_C_ARROW
    return m.SceneEntity(
        timestamp=_ts(ns),
        frame_id="culvert",
        id=f"viewpoint/{vp.get('roi_id')}",
        arrows=[
            m.ArrowPrimitive(
                pose=_pose(R, T_S_C2[:3, 3]),
                shaft_length=0.25,
                shaft_diameter=0.01,
                head_length=0.05,
                head_diameter=0.03,
                color=_color((0.1, 0.8, 0.4, 0.9)),
            )
        ],
        metadata=[m.KeyValuePair(key="cost", value=str(vp.get("cost")))],
    )


def finding_entity(ns: int, f: dict[str, Any]) -> fm.SceneEntity:
    """A finding at its wall centre, coloured by the assessment, with its description."""
    from foxglove import messages as m

    label = str(f.get("label") or "")
    rgba = LABEL_RGBA.get(label, _UNASSESSED_RGBA)
    c = np.asarray(f.get("center_S"), dtype=float)
    fid = str(f.get("id"))
    return m.SceneEntity(
        timestamp=_ts(ns),
        frame_id="culvert",
        id=f"finding/{fid}",
        spheres=[
            m.SpherePrimitive(
                pose=_pose(np.eye(3), c),
                size=m.Vector3(x=0.08, y=0.08, z=0.08),
                color=_color(rgba),
            )
        ],
        texts=[
            _text(ns, c + np.array([0.0, 0.0, 0.06]), f"{fid}: {label or 'not assessed'}", rgba)
        ],
        metadata=[
            m.KeyValuePair(key="label", value=label),
            m.KeyValuePair(key="description", value=str(f.get("description") or "")),
            m.KeyValuePair(key="x_m", value=str(f.get("x_m"))),
            m.KeyValuePair(key="clock", value=str(f.get("clock_label") or "")),
        ],
    )


# -- the run folder, read ----------------------------------------------------------------------
@dataclass
class _Run:
    """What the export needs of a run folder (read once, before anything is written)."""

    path: Path
    journal: list[dict[str, Any]]
    findings: list[dict[str, Any]]
    mission: dict[str, Any]
    rig: Any
    notes: list[str]

    @property
    def t0_wall_s(self) -> float:
        for e in self.journal:
            if e.get("type") == Entry.MISSION_START and isinstance(e.get("t_wall"), int | float):
                return float(e["t_wall"]) - float(e.get("t_sim_s") or 0.0)
        for e in self.journal:
            if isinstance(e.get("t_wall"), int | float):
                return float(e["t_wall"]) - float(e.get("t_sim_s") or 0.0)
        return 0.0


def _read(run_dir: Path) -> _Run:
    """The journal, findings (none yet for an interrupted mission), mission.json and rig."""
    from culvert_vision.runfolder import (
        RunLayout,
        read_journal,
        read_json_object,
        read_run,
        rig_of_run,
    )

    if not run_dir.is_dir():
        raise ExportError(f"{run_dir}: not a folder; pass a run folder such as runs/<mission-id>/")
    layout = RunLayout(run_dir)
    if not layout.journal.is_file():
        raise ExportError(f"{run_dir}: no journal.jsonl; there is no mission to export")
    contents = read_journal(layout.journal)
    notes = list(contents.warnings)
    if not contents.entries:
        raise ExportError(f"{run_dir}: journal.jsonl is empty; there is no mission to export")
    findings: list[dict[str, Any]] = []
    if layout.findings_json.is_file():
        run = read_run(run_dir)
        findings = [f.model_dump(mode="json") for f in run.findings.findings]
        mission, rig, rig_note = run.mission or {}, run.rig, run.rig_note
    else:
        notes.append("no findings.json (an interrupted mission?): exported without findings")
        mission = read_json_object(layout.mission_json, notes) or {}
        rig, rig_note = rig_of_run(run_dir)
    if rig_note:
        notes.append(rig_note)
    return _Run(run_dir, contents.entries, findings, mission, rig, notes)


def _file_bytes(run: _Run, rel: Any, sha256: Any, notes: list[str]) -> bytes | None:
    """Bytes of a file the journal names, checked against its recorded hash."""
    from culvert_vision.runfolder import RunLayout, sha256_bytes

    if not isinstance(rel, str):
        return None
    p = RunLayout(run.path).resolve(rel)
    if p is None or not p.is_file():
        notes.append(f"{rel}: named in the journal but not in the run folder; skipped")
        return None
    data = p.read_bytes()
    if isinstance(sha256, str) and sha256_bytes(data) != sha256:
        notes.append(f"{rel}: sha256 differs from the journal's; exported as it is on disk")
    return data


# -- writing -----------------------------------------------------------------------------------
class _Sink:
    """Foxglove channels on one private context, created on first use, counting messages."""

    def __init__(self, path: Path) -> None:
        import foxglove

        self.context = foxglove.Context()
        self.writer = foxglove.open_mcap(path, allow_overwrite=True, context=self.context)
        self._channels: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.span: list[int] = []

    def log(self, topic: str, msg: Any, ns: int) -> None:
        from foxglove import channels as fc

        ch = self._channels.get(topic)
        if ch is None:
            cls = getattr(fc, type(msg).__name__ + "Channel")
            ch = self._channels[topic] = cls(topic, context=self.context)
        ch.log(msg, log_time=ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.span = [min(self.span[0], ns), max(self.span[1], ns)] if self.span else [ns, ns]

    def close(self) -> None:
        self.writer.close()


def _calibration(ns: int, cam: Any, frame_id: str, width: int, height: int) -> Any:
    from foxglove import messages as m

    # A frame stored at another resolution than the rig's (scaled test runs) scales K with it.
    sx, sy = width / cam.width, height / cam.height
    K = [cam.fx * sx, 0.0, cam.cx * sx, 0.0, cam.fy * sy, cam.cy * sy, 0.0, 0.0, 1.0]
    return m.CameraCalibration(
        timestamp=_ts(ns),
        frame_id=frame_id,
        width=width,
        height=height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=K,
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[K[0], 0.0, K[2], 0.0, 0.0, K[4], K[5], 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def _write_view(
    sink: _Sink,
    run: _Run,
    ns: int,
    camera: str,
    T_S_C: NDArray[np.float64],
    rec: dict[str, Any],
    notes: list[str],
) -> None:
    """One camera's view: gimbal and optical-frame poses, the PNG as recorded, calibration.
    ``camera`` is ``camera1`` or ``camera2``; ``rec`` the journal's frame or capture record."""
    from foxglove import messages as m

    frame_id = f"{camera}_optical"
    T_S_G = np.eye(4)
    T_S_G[0, 3] = float(rec.get("x_m") or 0.0)
    transforms = [_transform(ns, "gimbal", T_S_G), _transform(ns, frame_id, T_S_C)]
    sink.log("/tf", m.FrameTransforms(transforms=transforms), ns)
    png = _file_bytes(run, rec.get("path"), rec.get("sha256"), notes)
    if png is not None:
        image = m.CompressedImage(timestamp=_ts(ns), frame_id=frame_id, data=png, format="png")
        sink.log(f"/{camera}/image", image, ns)
    cam = getattr(run.rig, camera)
    w, h = int(rec.get("width") or cam.width), int(rec.get("height") or cam.height)
    sink.log(f"/{camera}/calibration", _calibration(ns, cam, frame_id, w, h), ns)


def _write_frame(sink: _Sink, run: _Run, ns: int, fr: dict[str, Any], notes: list[str]) -> None:
    """A camera-1 observation: its view, and its registered depth."""
    T_S_C1 = check_transform(fr.get("T_S_C1"), f"frame {fr.get('path')}: T_S_C1")
    _write_view(sink, run, ns, "camera1", T_S_C1, fr, notes)
    depth = _file_bytes(run, fr.get("depth_path"), fr.get("depth_sha256"), notes)
    if depth is not None:
        sink.log("/camera1/depth", _depth_image(ns, depth), ns)


def _depth_image(ns: int, png: bytes) -> Any:
    """The run folder's 16-bit millimetre depth PNG as a 16UC1 RawImage (lossless)."""
    import io

    from foxglove import messages as m
    from PIL import Image

    mm = np.asarray(Image.open(io.BytesIO(png)), dtype=np.uint16)
    h, w = mm.shape
    return m.RawImage(
        timestamp=_ts(ns),
        frame_id="camera1_optical",
        width=w,
        height=h,
        encoding="16UC1",
        step=2 * w,
        data=mm.astype("<u2").tobytes(),
    )


def _write_capture(sink: _Sink, run: _Run, ns: int, cap: dict[str, Any], notes: list[str]) -> None:
    """A close-up: its view and the gimbal's joint angles."""
    from foxglove import messages as m

    pan, tilt = float(cap.get("pan_rad") or 0.0), float(cap.get("tilt_rad") or 0.0)
    if cap.get("T_S_C2") is not None:
        T_S_C2 = check_transform(cap["T_S_C2"], f"close-up {cap.get('path')}: T_S_C2")
    else:
        T_S_C2 = np.asarray(run.rig.T_S_C2(pan, tilt, float(cap.get("x_m") or 0.0)), dtype=float)
    _write_view(sink, run, ns, "camera2", T_S_C2, cap, notes)
    joints = [m.JointState(name="pan", position=pan), m.JointState(name="tilt", position=tilt)]
    sink.log("/gimbal/joint_states", m.JointStates(timestamp=_ts(ns), joints=joints), ns)


def _write_analysis(sink: _Sink, ns: int, event: dict[str, Any]) -> tuple[float, float, float]:
    """ROIs of one waypoint; returns its culvert fit (radius, centre y, centre z)."""
    from foxglove import messages as m

    rois = [roi_entity(ns, r) for r in event.get("rois") or []]
    if rois:
        sink.log("/scene/rois", m.SceneUpdate(entities=rois), ns)
    fit = event.get("fit") or {}
    return (
        float(fit.get("radius_m") or math.nan),
        float(fit.get("center_y_m") or 0.0),
        float(fit.get("center_z_m") or 0.0),
    )


def _write_plan(sink: _Sink, run: _Run, ns: int, plan: dict[str, Any]) -> None:
    from foxglove import messages as m

    ents = []
    for vp in plan.get("viewpoints") or []:
        if not vp.get("feasible"):
            continue
        T = np.asarray(run.rig.T_S_C2(vp["pan_rad"], vp["tilt_rad"], vp["x_m"]), dtype=float)
        ents.append(viewpoint_entity(ns, vp, T))
    if ents:
        sink.log("/scene/viewpoints", m.SceneUpdate(entities=ents), ns)


_LOG_LEVEL = {Entry.FAULT: "ERROR", Entry.SAFE_STATE: "WARNING", "battery_low": "WARNING"}


def _log_line(ns: int, e: dict[str, Any]) -> Any:
    """A journal line as a Foxglove log message: its type and a short summary of its payload."""
    import json

    from foxglove import messages as m

    kind = str(e.get("type"))
    payload = {k: v for k, v in e.items() if k not in ("seq", "type", "t_sim_s", "t_wall", "raw")}
    text = json.dumps(payload, default=str)
    if len(text) > 2000:
        text = text[:2000] + " ..."
    return m.Log(
        timestamp=_ts(ns),
        level=getattr(m.LogLevel, _LOG_LEVEL.get(kind, "INFO").capitalize()),
        message=f"{kind}: {text}",
        name=kind,
        file="journal.jsonl",
        line=int(e.get("seq") or 0),
    )


def _journal_stream(run: _Run) -> Iterator[tuple[int, dict[str, Any]]]:
    t0 = run.t0_wall_s
    for e in run.journal:
        yield ns_of(t0, float(e.get("t_sim_s") or 0.0)), e


def require_foxglove() -> None:
    """Raise :class:`ExportError` naming the extra when ``foxglove-sdk`` is not installed."""
    from culvert_vision.errors import require_extra

    require_extra("mcap", "MCAP export", "foxglove")


def default_output(run_dir: Path) -> Path:
    from culvert_vision.runfolder.layout import MISSION_MCAP

    return Path(run_dir) / MISSION_MCAP


def export_run(
    run_dir: str | Path, out: str | Path | None = None, *, overwrite: bool = False
) -> ExportSummary:
    """Write the run folder ``run_dir`` as MCAP (default ``RUN_DIR/mission.mcap``).

    Raises :class:`ExportError` for a folder with no journal or an existing output without
    ``overwrite``; files the journal names but the folder lacks are skipped and noted.
    """
    run_path = Path(run_dir)
    path = Path(out) if out is not None else default_output(run_path)
    if path.exists() and not overwrite:
        raise ExportError(f"{path} exists; pass --force to replace it, or --out another file")
    run = _read(run_path)
    notes = list(run.notes)
    tmp = path.with_name(path.name + ".partial")
    tmp.unlink(missing_ok=True)
    sink = _Sink(tmp)
    try:
        _write_mission(sink, run, notes)
    finally:
        sink.close()
    tmp.replace(path)
    start, end = sink.span or [0, 0]
    return ExportSummary(path, dict(sink.counts), start, end, notes)


def _write_mission(sink: _Sink, run: _Run, notes: list[str]) -> None:
    from foxglove import messages as m

    radii: list[float] = []
    centre = (0.0, 0.0)
    end_ns = 0
    for ns, e in _journal_stream(run):
        end_ns = max(end_ns, ns)
        kind = e.get("type")
        sink.log("/mission/log", _log_line(ns, e), ns)
        if kind == Entry.OBSERVATION and isinstance(event_field(e, "frame"), dict):
            _write_frame(sink, run, ns, event_field(e, "frame"), notes)
        elif kind == Entry.CAPTURE and isinstance(event_field(e, "capture"), dict):
            _write_capture(sink, run, ns, event_field(e, "capture"), notes)
        elif kind == Entry.FUSION and isinstance(e.get("event"), dict):
            r, cy, cz = _write_analysis(sink, ns, e["event"])
            if math.isfinite(r):
                radii.append(r)
                centre = (cy, cz)
        elif kind == Entry.PLAN and isinstance(event_field(e, "plan"), dict):
            _write_plan(sink, run, ns, event_field(e, "plan"))
    t0 = ns_of(run.t0_wall_s, 0.0)
    cfg = run.mission.get("config") or {}
    radius = float(np.median(radii)) if radii else float(cfg.get("nominal_radius_m") or 0.6)
    length = float(cfg.get("length_m") or max([f.get("x_m") or 0.0 for f in run.findings] + [1.0]))
    sink.log(
        "/scene/culvert", m.SceneUpdate(entities=[culvert_entity(t0, length, radius, centre)]), t0
    )
    placed = [f for f in run.findings if f.get("center_S") is not None]
    if placed:
        sink.log(
            "/scene/findings",
            m.SceneUpdate(entities=[finding_entity(end_ns, f) for f in placed]),
            end_ns,
        )
    sink.writer.write_metadata(
        "culvert-vision/mission",
        {
            "mission_id": str(run.mission.get("mission_id") or run.path.name),
            "scene": str(run.mission.get("scene") or ""),
            "rig": str(getattr(run.rig, "name", "")),
            "findings": str(len(run.findings)),
            "notes": "; ".join(notes),
        },
    )
