"""A tiled ROI's assessor sees all its tiles and their mosaic registered on the wall: the
runner builds it from the close-ups and the culvert fit, the scripted, offline and OpenAI
assessors get it (the VLM as one more image, with words saying what it is), and the request
journal's note and the answer's meta say what it was."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from culvert_vision.condition.wallmap import wall_map
from culvert_vision.config import load_rig
from culvert_vision.core.observation import Camera2Frame, WallMosaic
from culvert_vision.core.ports import RoiProposal
from culvert_vision.geometry import CulvertCircle
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.mosaic import roi_mosaic
from culvert_vision.mission.records import Extent, FitRecord
from culvert_vision.mission.runner import _call_assessor, _mosaic_request
from culvert_vision.mission.testing import ScriptedAssessor

CIRCLE = CulvertCircle(0.6, 0.0, -0.05)
CAM = PinholeCamera(640, 512, 700.0, 700.0, 320.0, 256.0)
FIT = FitRecord(0, CIRCLE.radius_m, CIRCLE.center_y_m, CIRCLE.center_z_m, "fit")
#: A dark stain 0.7 m along the barrel at 3 o'clock: wider than one close-up (0.54 m).
STAIN_X, STAIN_A = 1.6, math.pi / 2 - 0.08
EXTENT = Extent(1.25, 1.95, STAIN_A - 0.25, STAIN_A + 0.25)


def _closeup(rig: Rig, x_m: float) -> Camera2Frame:
    """A close-up from x_m panned 75 deg right of grey wall with the stain."""
    pan = -math.radians(75.0)
    T = rig.T_S_C2(pan, 0.0, x_m)
    wm = wall_map(CAM, T, CIRCLE)
    s = np.mod(wm.angle_rad, 2 * math.pi) * CIRCLE.radius_m
    r = np.hypot((wm.x_m - STAIN_X) / 0.35, (s - STAIN_A * CIRCLE.radius_m) / 0.15)
    g = np.where(r < 1.0, 0.2, 0.55)
    rgb = np.round(np.repeat(g[..., None], 3, axis=-1) * 255).astype(np.uint8)
    return Camera2Frame(rgb, CAM, pan, 0.0, x_m, T, 0.0)


@pytest.fixture(scope="module")
def closeups() -> list[Camera2Frame]:
    rig = load_rig()
    return [_closeup(rig, x) for x in (1.2, 1.65)]


@pytest.fixture(scope="module")
def mosaic(closeups: list[Camera2Frame]) -> WallMosaic:
    m = roi_mosaic(closeups, FIT, EXTENT)
    assert m is not None
    return m


HYP = RoiProposal(
    box=(0.3, 0.3, 0.7, 0.5), rationale="dark wet band", follow_up_probability=1.0, confidence=0.8
)


def test_the_mosaic_is_the_tiles_registered_on_the_wall(
    closeups: list[Camera2Frame], mosaic: WallMosaic
) -> None:
    m = mosaic
    assert m.tiles == 2 and m.seen_share > 0.7
    # The stain's centre is dark in the mosaic, plain wall beside it is not.
    xx = np.array([STAIN_X, STAIN_X + 0.38])
    aa = np.array([STAIN_A, STAIN_A])
    assert m.seen_at(xx, aa).all()
    u = ((xx - m.x_range_m[0]) / m.cell_m).astype(int)
    v = ((aa - m.angle_range_rad[0]) * m.radius_m / m.cell_m).astype(int)
    stain, wall = m.rgb[v, u, 0]
    assert stain < 80 < wall, (stain, wall)
    assert roi_mosaic(closeups[:1], FIT, EXTENT) is None  # one close-up: nothing to join


def test_a_tiled_roi_s_assessor_gets_every_tile_and_the_mosaic(
    closeups: list[Camera2Frame],
) -> None:
    a = ScriptedAssessor()
    hyp = RoiProposal(HYP.box, HYP.rationale, 1.0, 0.8, extra={"roi_id": "W00-R1"})
    res = _call_assessor(a, hyp, closeups, None, (FIT, EXTENT))  # type: ignore[arg-type]
    n, mos = a.shown["W00-R1"]
    assert n == 2 and mos is not None and mos.tiles == 2
    assert res.meta["mosaic"]["tiles"] == 2 and res.meta["mosaic"]["seen_share"] > 0.7
    req = _mosaic_request(2, FIT, EXTENT)  # what the request journal says it will show
    assert req["x_range_m"][0] < EXTENT.x_min_m and req["x_range_m"][1] > EXTENT.x_max_m
    json.dumps(req)
    # an ROI of one close-up: no mosaic
    _call_assessor(a, hyp, closeups[:1], None)  # type: ignore[arg-type]
    assert a.shown["W00-R1"] == (1, None)


def test_the_offline_assessor_weighs_the_mosaic_as_one_more_view(
    closeups: list[Camera2Frame], mosaic: WallMosaic
) -> None:
    from culvert_vision.app.vlm import make_assessor

    res = make_assessor("offline").assess(HYP, closeups, None, mosaic=mosaic)
    assert res.ok and res.meta["best_view"] in {"mosaic", "close-up 1", "close-up 2"}


def test_the_vlm_is_sent_the_mosaic_after_the_tiles(
    closeups: list[Camera2Frame], mosaic: WallMosaic, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("openai")
    monkeypatch.setenv("OPENAI_COMPATIBLE_API_KEY", "sk-test-0123456789abcdef")
    from culvert_vision.app.vlm import make_assessor
    from culvert_vision.vlm.fake_server import FakeOpenAIServer, Reply

    answer = {"rationale": "dark band", "label": "Confirmed", "description": "A wet band."}
    with FakeOpenAIServer() as srv:
        srv.push(Reply(text=json.dumps(answer)))
        a = make_assessor(
            "openai-compatible", base_url=srv.base_url, model="m", timeout_s=5.0, max_retries=1
        )
        res = a.assess(HYP, closeups, None, mosaic=mosaic)
        content = srv.requests[-1].body["messages"][1]["content"]
    assert res.ok and res.label == "Confirmed"
    assert len(content) == 4  # the text, 2 close-ups, the mosaic
    text = content[0]["text"]
    assert "2 close-up" in text and "mosaic of these 2 close-ups registered on the wall" in text
