"""Offline proposer: synthetic frames with known anomalies, and every real defect photo."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from culvert_vision.app.vlm import make_assessor, make_proposer
from culvert_vision.geometry import PinholeCamera, Rig
from culvert_vision.perception.observation import Camera1Frame, Camera2Frame
from culvert_vision.perception.offline import (
    OfflineAssessor,
    OfflineConfig,
    OfflineProposer,
    analyse,
    colour_name,
)
from culvert_vision.vlm.types import RoiProposal

REAL = (
    Path(__file__).resolve().parents[2]
    / ".."
    / "shared"
    / "data"
    / "real-defects"
    / "crspee-train7"
)
REAL = Path("/work/shared/data/real-defects/crspee-train7") if not REAL.exists() else REAL
#: Drone tiles of harbour quay walls with crack boxes (Komi et al., Sensors 25, 4325, 2025;
#: CC BY-SA 4.0), read where they lie, never copied into the repository.
QUAY = REAL.parents[1] / "real-cracks" / "quay-walls"


def _wall(h: int = 180, w: int = 320, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.array([120.0, 118.0, 112.0])
    img = base + rng.normal(0, 4, (h, w, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


def _frame(rgb: np.ndarray, depth: np.ndarray | None = None) -> Camera1Frame:
    h, w = rgb.shape[:2]
    cam = PinholeCamera(w, h, 0.4125 * w, 0.4125 * w, w / 2, h / 2)
    return Camera1Frame(rgb=rgb, depth=depth, camera=cam, T_S_C1=np.eye(4), x_m=0.0, stamp_s=0.0)


def _iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def test_finds_a_rust_stain_and_names_its_colour() -> None:
    img = _wall()
    img[40:80, 200:260] = (150, 85, 40)  # orange-brown
    res = OfflineProposer().propose(_frame(img))
    assert res.ok and res.rois
    top = res.rois[0]
    assert _iou(top.box, (200 / 320, 40 / 180, 260 / 320, 80 / 180)) > 0.5
    assert "orange-brown" in top.rationale.lower()
    assert "right" in top.rationale  # frame-relative wording without depth
    assert sum(r.follow_up_probability for r in res.rois) == pytest.approx(1.0)
    assert all(0 <= v <= 1 for r in res.rois for v in r.box)


def test_plain_wall_proposes_nothing_and_says_so() -> None:
    res = OfflineProposer().propose(_frame(_wall(seed=3)))
    assert res.ok
    assert res.rois == ()
    assert "nothing" in res.meta["note"]


def test_thin_dark_crack_is_found() -> None:
    img = _wall(seed=1)
    for i in range(120):
        img[30 + i, 100 + i // 2 : 102 + i // 2] = (40, 40, 40)
    res = OfflineProposer().propose(_frame(img))
    assert res.rois
    box = res.rois[0].box
    assert box[0] < 110 / 320 < 160 / 320 < box[2] and box[1] < 40 / 180


def _culvert_depth(cam: PinholeCamera, radius: float, T_S_C: np.ndarray) -> np.ndarray:
    from culvert_vision.geometry import CulvertCircle
    from culvert_vision.perception.fusion import ray_cylinder_depth

    uv = cam.pixel_grid(1).reshape(-1, 2)
    z = ray_cylinder_depth(uv, cam, T_S_C, CulvertCircle(radius, 0.0, 0.0))
    return z.reshape(cam.height, cam.width).astype(np.float32)


def test_depth_gives_metric_size_clock_and_finds_a_hole_in_the_wall() -> None:
    rig = Rig(
        camera1=PinholeCamera(320, 180, 132, 132, 160, 90),
        camera2=PinholeCamera(320, 180, 132, 132, 160, 90),
    )
    cam = rig.camera1
    T = rig.T_S_C1(0.0)
    depth = _culvert_depth(cam, 0.6, T)
    img = _wall()
    # Light falloff with depth: a point light at the camera.
    img = np.clip(
        img * np.clip((1.0 / np.maximum(depth, 0.3)) ** 1.5, 0, 2)[..., None] * 1.5, 0, 255
    )
    img = img.astype(np.uint8)
    # A spall on the right wall: depth pushed 8 cm behind the wall, no colour change.
    patch = (slice(70, 110), slice(250, 290))
    depth2 = depth.copy()
    ray_scale = depth2[patch] * (0.68 / 0.6)
    depth2[patch] = ray_scale
    res = OfflineProposer().propose(
        Camera1Frame(rgb=img, depth=depth2, camera=cam, T_S_C1=T, x_m=0.0, stamp_s=0.0)
    )
    assert res.ok and res.rois, res.meta
    assert res.meta["culvert_fit"]["radius_m"] == pytest.approx(0.6, abs=0.02)
    top = res.rois[0]
    assert "behind the fitted wall" in top.rationale
    assert "o'clock" in top.rationale or ":30" in top.rationale
    clock = top.extra["measurements"]["clock"]
    assert 2.0 <= clock <= 4.0  # right wall
    assert "size_m" in top.extra["measurements"]
    # Without the hole, and with the falloff undone, the plain wall raises nothing strong.
    plain = OfflineProposer().propose(
        Camera1Frame(rgb=img, depth=depth, camera=cam, T_S_C1=T, x_m=0.0, stamp_s=0.0)
    )
    assert all("behind the fitted wall" not in r.rationale for r in plain.rois)


def test_colour_names() -> None:
    assert colour_name(0, 15, 30) == "orange-brown"
    assert colour_name(20, 1, 1).startswith("pale")
    assert colour_name(-20, 0, 2) == "dark"
    assert colour_name(0, -20, 10) == "greenish"


def test_bad_input_is_a_clear_error_for_analyse_and_a_failure_for_propose() -> None:
    with pytest.raises(ValueError, match="uint8"):
        analyse(np.zeros((10, 10, 3), dtype=np.float32))
    f = _frame(_wall())
    bad = Camera1Frame(
        rgb=f.rgb[..., 0], depth=None, camera=f.camera, T_S_C1=np.eye(4), x_m=0, stamp_s=0
    )  # type: ignore[arg-type]
    res = OfflineProposer().propose(bad)
    assert res.failure is not None and res.failure.kind == "other"


def test_factory_gives_offline_and_rejects_unknown() -> None:
    from culvert_vision.app.vlm import BackendError

    p = make_proposer("offline", z_threshold=5.0)
    assert isinstance(p, OfflineProposer) and p.config.z_threshold == 5.0
    assert isinstance(make_assessor("offline"), OfflineAssessor)
    with pytest.raises(BackendError, match="did you mean 'offline'"):
        make_proposer("ofline")
    with pytest.raises(BackendError, match="run_dir"):
        make_proposer("replay")


def test_offline_assessor_confirms_a_stain_and_rejects_a_plain_wall() -> None:
    cam = PinholeCamera(320, 180, 300, 300, 160, 90)
    stain = _wall(seed=4)
    stain[50:130, 110:210] = (150, 85, 40)
    hyp = RoiProposal(
        box=(0.4, 0.4, 0.6, 0.6), rationale="orange-brown staining", follow_up_probability=1
    )

    def c2(rgb: np.ndarray) -> Camera2Frame:
        return Camera2Frame(
            rgb=rgb, camera=cam, pan_rad=0, tilt_rad=0, x_m=0, T_S_C2=np.eye(4), stamp_s=0
        )

    a = OfflineAssessor()
    yes = a.assess(hyp, [c2(stain)])
    no = a.assess(hyp, [c2(_wall(seed=5))])
    assert yes.label == "Confirmed" and "no VLM" in yes.description
    assert no.label == "Not Confirmed"
    assert a.assess(hyp, []).failure is not None


@pytest.mark.skipif(not REAL.exists(), reason="real defect photos not present")
def test_runs_on_every_real_photo() -> None:
    from PIL import Image

    files = sorted(REAL.glob("*.jpg"))
    assert len(files) >= 60
    proposer = OfflineProposer(work_width=160)  # fast; the analysis is scale-free
    n_with = 0
    for f in files:
        with Image.open(f) as im:
            im.draft("RGB", (400, 400))  # JPEG DCT scaling: decode small, fast
            rgb = np.asarray(im.convert("RGB"))
        res = proposer.propose(_frame(rgb))
        assert res.ok, (f.name, res.failure)
        for r in res.rois:
            x0, y0, x1, y1 = r.box
            assert 0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1, f.name
            assert r.rationale.endswith(".")
        if res.rois:
            n_with += 1
            assert sum(r.follow_up_probability for r in res.rois) == pytest.approx(1.0)
    # Every photo shows a crack or a spall; nearly all should raise something.
    assert n_with >= 0.9 * len(files)


@pytest.mark.skipif(not QUAY.exists(), reason="quay-wall photos not present")
def test_a_whole_photo_of_a_real_cracked_wall_gets_an_roi_on_the_labelled_crack() -> None:
    """``propose IMAGE`` (no depth) on a tile of the held-out site (o6, on which no setting was
    chosen): some ROI overlaps the labelled crack box (IoU >= 0.1 or its centre inside:
    benchmarks/real_proposer.py's rule), and every ROI of this one-crack tile lies on it."""
    from culvert_vision.cli.vlm import camera1_frame

    name = "o6-MAX_0954_4_17"
    cls, cx, cy, w, h = (float(v) for v in (QUAY / "labels" / f"{name}.txt").read_text().split())
    crack = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
    assert cls == 0  # a crack
    res = OfflineProposer().propose(camera1_frame(QUAY / "images" / f"{name}.jpg", None, None))
    assert res.ok and res.rois

    def on_crack(b: tuple[float, float, float, float]) -> bool:
        ix = max(0.0, min(b[2], crack[2]) - max(b[0], crack[0]))
        iy = max(0.0, min(b[3], crack[3]) - max(b[1], crack[1]))
        area = (b[2] - b[0]) * (b[3] - b[1]) + w * h - ix * iy
        centre_in = (
            crack[0] <= (b[0] + b[2]) / 2 <= crack[2] and crack[1] <= (b[1] + b[3]) / 2 <= crack[3]
        )
        return ix * iy / area >= 0.1 or centre_in

    assert all(on_crack(r.box) for r in res.rois), [r.box for r in res.rois]


def test_a_photo_without_depth_takes_the_photo_settings() -> None:
    """A frame without depth is judged with the photo_* settings (more ROIs, thin dark lines
    judged along segments); a culvert frame keeps the waypoint's."""
    cfg = OfflineConfig()
    photo = cfg.for_photo()
    assert photo.max_rois == cfg.photo_max_rois == 5 and cfg.max_rois == 3
    assert OfflineConfig(photo_max_rois=None).for_photo().max_rois == 3
    assert OfflineConfig(photo_appearance_cues=("dark",)).for_photo().appearance_cues == ("dark",)
    with pytest.raises(ValueError, match="unknown cue"):
        OfflineConfig(photo_appearance_cues=("sparkle",))
    # A long thin dark line on speckled grain: the photo path finds it, the grain alone not.
    rng = np.random.default_rng(4)
    img = np.clip(128 + rng.normal(0, 14, (256, 256, 3)), 0, 255)
    img[rng.uniform(size=(256, 256)) < 0.04] *= 0.55  # dark pores, as real aggregate
    grain = img.astype(np.uint8)
    cracked = img.copy()
    for x in range(30, 226):
        y = int(128 + 20 * np.sin(x / 25.0))
        cracked[y : y + 2, x] *= 0.45
    boxes = [r.box for r in OfflineProposer().propose(_frame(cracked.astype(np.uint8))).rois]
    assert any(b[1] <= 0.5 <= b[3] and b[2] - b[0] > 0.3 for b in boxes), boxes
    assert len(OfflineProposer().propose(_frame(grain)).rois) <= 1


def test_config_rejects_unknown_cues_and_keys() -> None:
    from pydantic import ValidationError

    from culvert_vision.perception.offline import OfflineConfig

    with pytest.raises(ValidationError, match="unknown cue"):
        OfflineConfig(appearance_cues=("colour", "sparkle"))
    with pytest.raises(ValidationError, match="extra"):
        OfflineProposer(z_treshold=3.0)
    assert OfflineProposer(appearance_cues=("colour",)).config.appearance_cues == ("colour",)


def test_water_and_range_bands_group_the_statistics() -> None:
    """With depth and a wall fit, appearance is judged per band of range x wall sector x
    ranged/unranged: pixels with no depth (water) form their own groups."""
    from culvert_vision.perception.offline import OfflineConfig, wall_groups

    rig = Rig(
        camera1=PinholeCamera(320, 180, 132, 132, 160, 90),
        camera2=PinholeCamera(320, 180, 132, 132, 160, 90),
    )
    cam, T = rig.camera1, rig.T_S_C1(0.0)
    depth = _culvert_depth(cam, 0.6, T)
    depth[150:, :] = np.nan  # the invert under water: no stereo
    from culvert_vision.geometry import CulvertCircle

    g = wall_groups(depth.astype(np.float64), cam, T, CulvertCircle(0.6, 0.0, 0.0), OfflineConfig())
    assert g is not None and g.shape == depth.shape
    ranged = set(np.unique(g[:140][np.isfinite(depth[:140])]))
    unranged = set(np.unique(g[150:]))
    assert ranged and unranged and not (ranged & unranged)
    assert all(v % 2 == 0 for v in unranged)  # the ranged bit is off


def test_offline_assessor_uses_the_proposal_frame_when_the_stain_fills_the_closeup() -> None:
    cam = PinholeCamera(320, 180, 300, 300, 160, 90)
    rust = np.clip(
        np.array([150.0, 85.0, 40.0]) + np.random.default_rng(7).normal(0, 3, (180, 320, 3)), 0, 255
    )
    c2 = Camera2Frame(
        rgb=rust.astype(np.uint8),
        camera=cam,
        pan_rad=0,
        tilt_rad=0,
        x_m=0,
        T_S_C2=np.eye(4),
        stamp_s=0,
    )
    hyp = RoiProposal(box=(0.4, 0.4, 0.6, 0.6), rationale="staining", follow_up_probability=1)
    a = OfflineAssessor()
    alone = a.assess(hyp, [c2])
    assert alone.label == "Not Confirmed"  # no surround to compare with
    with_frame = a.assess(hyp, [c2], frame=_frame(_wall()))
    assert with_frame.label == "Confirmed" and "orange-brown" in with_frame.description
    assert with_frame.meta["measurements"]["colour_de"] > 10


def test_offline_assessor_sees_cracks_in_the_centre() -> None:
    cam = PinholeCamera(320, 180, 300, 300, 160, 90)
    img = _wall(seed=8)
    for k in range(5):
        for i in range(60):
            img[60 + i, 120 + 15 * k + i // 4] = (45, 45, 45)
    c2 = Camera2Frame(
        rgb=img, camera=cam, pan_rad=0, tilt_rad=0, x_m=0, T_S_C2=np.eye(4), stamp_s=0
    )
    res = OfflineAssessor().assess(
        RoiProposal(box=(0, 0, 1, 1), rationale="cracks", follow_up_probability=1), [c2]
    )
    assert res.label in ("Confirmed", "Partially Confirmed"), res.meta
    assert res.meta["measurements"]["evidence_structure"] >= 1.0


# -- the culvert model behind the proposer (water, range, repeated structure) -------------
def _rig() -> Rig:
    return Rig(
        camera1=PinholeCamera(320, 180, 132, 132, 160, 90),
        camera2=PinholeCamera(320, 180, 132, 132, 160, 90),
    )


def test_water_level_from_where_the_ranged_wall_stops() -> None:
    from culvert_vision.geometry import CulvertCircle, wall_point
    from culvert_vision.geometry.culvert import estimate_water_z

    c = CulvertCircle(0.6, 0.0, 0.0)
    rng = np.random.default_rng(2)
    ang = rng.uniform(0, 2 * np.pi, 4000)
    x = rng.uniform(0.5, 6.0, 4000)
    pts = np.stack([wall_point(xi, ai, c) for xi, ai in zip(x, ang, strict=True)])
    assert estimate_water_z(pts, c) is None  # the whole ring ranged: a dry invert
    water_z = -0.4
    wet = pts[pts[:, 2] > water_z]  # stereo cannot range the water, nor the wall under it
    assert estimate_water_z(wet, c) == pytest.approx(water_z, abs=0.01)


def test_wall_model_tells_water_from_wall_and_measures_the_water_line() -> None:
    from culvert_vision.geometry import CulvertCircle
    from culvert_vision.perception.offline.wall import WALL, WATER, wall_model

    rig = _rig()
    cam, T = rig.camera1, rig.T_S_C1(0.0)
    c = CulvertCircle(0.6, 0.0, 0.0)
    m = wall_model(cam, T, c, -0.4)
    assert m.surface.shape == (180, 320)
    assert np.all(m.surface[:20] == WALL)  # the crown
    assert np.count_nonzero(m.surface[-20:] == WATER) > 0.5 * 20 * 320  # the invert: water
    assert m.surface[-1, 160] == WATER
    on_wall = m.surface == WALL
    assert np.all(m.waterline_m[on_wall] >= -1e-9)
    assert np.all(m.waterline_m[m.surface == WATER] <= 1e-9)
    # Water mirrors the wall beyond it: what it shows is farther than the water itself.
    wet = m.surface == WATER
    assert np.all(m.mirror_range_m[wet] >= m.range_m[wet])
    dry = wall_model(cam, T, c, None)
    assert not np.any(dry.surface == WATER) and np.all(np.isnan(dry.waterline_m))


def test_repeated_structure_explains_a_ring_joint_but_not_a_local_patch() -> None:
    from culvert_vision.geometry import CulvertCircle
    from culvert_vision.perception.offline.wall import repeated_structure, wall_model

    rig = _rig()
    cam, T = rig.camera1, rig.T_S_C1(0.0)
    m = wall_model(cam, T, CulvertCircle(0.6, 0.0, 0.0), None)
    z = np.zeros(m.range_m.shape)
    ring = (m.x_m > 2.0) & (m.x_m < 2.06)
    patch = (m.x_m > 1.0) & (m.x_m < 1.3) & (m.angle_rad > 1.2) & (m.angle_rad < 1.6)
    z[ring] = 5.0
    z[patch] = 5.0
    rep = repeated_structure(z, m, np.ones(z.shape, bool))
    assert np.median(rep[ring]) == pytest.approx(5.0)
    assert np.median(rep[patch]) == pytest.approx(0.0)
    assert np.all(rep >= 0)


def test_confidence_is_calibrated_monotone_and_bounded() -> None:
    from culvert_vision.perception.offline import _confidence

    vals = [_confidence(s) for s in (0.5, 2, 5, 18, 55, 1e4)]
    assert vals == sorted(vals) and 0 < vals[0] < 0.1 and vals[-1] < 1
    assert _confidence(55) > 0.5 > _confidence(5)


@pytest.mark.slow
def test_simulated_culvert_plain_stretch_is_quiet_and_defects_are_found() -> None:
    """On the simulated Culvert 110: a stretch with no defect in view raises nothing (the wet
    band at the water line, the dark far end and the ring joints are not anomalies), and the
    ice and rust seen from x = 5 m are both proposed."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.sim import load_scene, make_sim_robot

    scene = load_scene("culvert-110")
    robot = make_sim_robot(scene, load_rig(), seed=0)
    robot.connect()
    robot.lights.set_flood(True)
    proposer = OfflineProposer()
    robot.base.move_to(30.0)
    quiet = proposer.propose(robot.camera1.capture())
    assert quiet.ok and quiet.rois == (), [r.rationale for r in quiet.rois]
    robot.base.move_to(5.0)
    frame = robot.camera1.capture()
    res = proposer.propose(frame)
    assert res.ok and res.rois
    assert frame.truth is not None
    mask, ids = frame.truth["defect_mask"], list(frame.truth["defect_ids"])
    H, W = mask.shape
    hit = set()
    for r in res.rois:
        x0, y0, x1, y1 = (
            int(r.box[0] * W),
            int(r.box[1] * H),
            int(r.box[2] * W),
            int(r.box[3] * H),
        )
        sub = mask[y0:y1, x0:x1]
        vals, counts = np.unique(sub[sub > 0], return_counts=True)
        hit |= {ids[v - 1] for v, n in zip(vals, counts, strict=True) if n >= 0.05 * sub.size}
    kinds = {d.id: d.kind for d in scene.defects}
    assert {"ice_invert", "rust_staining"} <= {kinds[d] for d in hit}
    assert res.meta["water_z_m"] is not None
    assert all(0.0 < r.confidence < 1.0 for r in res.rois if r.confidence is not None)


def _ringed_culvert(
    seed: int,
    *,
    step_m: float = 0.015,
    arc_deg: float = 240.0,
    start_deg: float = 240.0,
    x_m: tuple[float, float] = (2.0, 2.05),
) -> tuple[Camera1Frame, Camera1Frame]:
    """A culvert frame (stereo-like noise growing as z^2) with a piece of wall at ``x_m``
    standing ``step_m`` proud (negative: behind) over ``arc_deg`` from ``start_deg``
    clockwise (default: a band from 8 o'clock over the crown, a joint offset's step, under
    the per-patch tolerance), and the same frame without it."""
    from culvert_vision.geometry import CulvertCircle
    from culvert_vision.geometry.culvert import wall_angle
    from culvert_vision.geometry.transforms import apply_transform
    from culvert_vision.perception.fusion import ray_cylinder_depth

    rig = _rig()
    cam, T = rig.camera1, rig.T_S_C1(0.0)
    uv = cam.pixel_grid(1).reshape(-1, 2)
    z0 = ray_cylinder_depth(uv, cam, T, CulvertCircle(0.6, 0.0, 0.0))
    z1 = ray_cylinder_depth(uv, cam, T, CulvertCircle(0.6 - step_m, 0.0, 0.0))
    ok = np.isfinite(z0)
    p_S = np.full((len(z0), 3), np.nan)
    p_S[ok] = apply_transform(T, cam.backproject(uv[ok], z0[ok]))
    with np.errstate(invalid="ignore"):
        rel = np.mod(wall_angle(np.nan_to_num(p_S)) - np.radians(start_deg), 2 * np.pi)
        band = ok & (p_S[:, 0] >= x_m[0]) & (p_S[:, 0] < x_m[1]) & (rel <= np.radians(arc_deg))
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1.0, z0.shape) * 0.002 * np.nan_to_num(z0) ** 2
    plain = (z0 + noise).reshape(cam.height, cam.width).astype(np.float32)
    ringed = np.where(band, z1, z0) + noise
    ringed = ringed.reshape(cam.height, cam.width).astype(np.float32)
    img = _wall(seed=seed)

    def frame(depth: np.ndarray) -> Camera1Frame:
        return Camera1Frame(rgb=img, depth=depth, camera=cam, T_S_C1=T, x_m=0.0, stamp_s=0.0)

    return frame(ringed), frame(plain)


def test_ring_residual_finds_a_joint_offset_under_the_patch_tolerance() -> None:
    for seed in range(2):
        ringed, plain = _ringed_culvert(seed)
        off = OfflineProposer(select=False, ring_residual=False, pooled_residual=False)
        on = OfflineProposer(select=False, pooled_residual=False)
        # The per-patch cue alone does not see a 1.5 cm step.
        assert not any(
            1.9 <= a.measurements.get("x_m", 0) <= 2.15 and "protrudes" in a.cues
            for a in off.candidates(ringed)[0]
        )
        found, meta = on.candidates(ringed)
        rings = meta["ring_residual"]
        assert all(1.95 <= r["x_m"] <= 2.1 for r in rings), rings
        assert any(r["dev_m"] == pytest.approx(-0.015, abs=0.005) for r in rings), rings
        hit = [a for a in found if "protrudes" in a.cues and 1.9 <= a.measurements["x_m"] <= 2.15]
        assert hit and "proud of the fitted wall" in hit[0].rationale
        # Noise alone raises no ring, and the ring's candidates are added to the others,
        # which stay as they were.
        assert "ring_residual" not in on.candidates(plain)[1]
        base = {a.box for a in off.candidates(ringed)[0]}
        assert base <= {a.box for a in found}


def test_ring_residual_leaves_a_local_bump_to_the_patch_cue() -> None:
    # The same 1.5 cm step over 25 degrees of wall: not a ring.
    ringed, _ = _ringed_culvert(0, arc_deg=25.0)
    _, meta = OfflineProposer(select=False).candidates(ringed)
    assert "ring_residual" not in meta


def test_pooled_residual_finds_a_shallow_spall_under_the_patch_tolerance() -> None:
    # 2 cm of material lost over 0.5 m x 40 degrees of the right wall, 1.4-1.9 m ahead.
    spall = {"step_m": -0.02, "arc_deg": 40.0, "start_deg": 60.0, "x_m": (1.4, 1.9)}
    for seed in range(2):
        spalled, plain = _ringed_culvert(seed, **spall)  # type: ignore[arg-type]

        def near(found: list[Any]) -> list[Any]:
            return [
                a
                for a in found
                if "behind_wall" in a.cues
                and 1.3 <= a.measurements.get("x_m", 0) <= 2.0
                and 1.5 <= a.measurements.get("clock", 0) <= 3.5
            ]

        patch_only = OfflineProposer(select=False, ring_residual=False, pooled_residual=False)
        assert not near(patch_only.candidates(spalled)[0])
        on = OfflineProposer(select=False)
        hit = near(on.candidates(spalled)[0])
        assert hit and "behind the fitted wall" in hit[0].rationale
        assert not [a for a in on.candidates(plain)[0] if "behind_wall" in a.cues]
