from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.config.rig import load_rig
from culvert_vision.errors import UserError
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Box3, Rig
from culvert_vision.runfolder import (
    FINDINGS_INVALID_JSON,
    FindingsError,
    FindingsWriteError,
    Journal,
    RigRecordError,
    RunLayout,
    atomic_write_bytes,
    load_findings,
    read_journal,
    read_mission,
    read_run,
    rig_from_json,
    rig_from_mission,
    rig_of_run,
    rig_to_json,
    write_findings,
    write_mission,
    write_new,
)


def custom_rig() -> Rig:
    """Another axial speed, another camera-2 mount and lens, a pitched camera-1, odd limits."""
    base = load_rig()
    return dataclasses.replace(
        base,
        name="custom-rig",
        camera2=PinholeCamera(1224, 1024, 1160.0, 1161.5, 611.7, 512.3),
        t_G_C2=(0.085, -0.012, 0.031),
        t_G_C1=(0.21, 0.015, -0.113),
        pitch1_rad=math.radians(7.5),
        pan_limits_rad=(math.radians(-47.3), math.radians(51.1)),
        tilt_limits_rad=(-0.3, 0.41),
        base_speed_m_s=0.17,
        settle_s=2.25,
        slew_rad_s=0.9,
        depth_range_m=(0.4, 12.0),
        body_keepout_G=Box3((-0.9, -0.25, -0.6), (0.05, 0.25, -0.12)),
    )


def _through_json(doc: dict) -> dict:
    return json.loads(json.dumps(doc))


def test_custom_rig_round_trips_exactly() -> None:
    rig = custom_rig()
    back = rig_from_json(_through_json(rig_to_json(rig)))
    assert back == rig
    assert back.t_G_C2 == (0.085, -0.012, 0.031) and back.base_speed_m_s == 0.17


finite = st.floats(-10.0, 10.0, allow_nan=False, allow_subnormal=True)


@settings(max_examples=60, deadline=None)
@given(
    t2=st.tuples(finite, finite, finite),
    speed=st.floats(1e-3, 5.0),
    pan=st.floats(0.01, 3.0),
    fx=st.floats(10.0, 1e4),
)
def test_any_rig_round_trips_bit_for_bit(
    t2: tuple[float, float, float], speed: float, pan: float, fx: float
) -> None:
    rig = dataclasses.replace(
        load_rig(),
        t_G_C2=t2,
        base_speed_m_s=speed,
        pan_limits_rad=(-pan, pan / 3.0),
        camera1=PinholeCamera(640, 360, fx, fx * 1.0001, 320.1, 179.9),
    )
    assert rig_from_json(_through_json(rig_to_json(rig))) == rig


def test_a_broken_rig_record_names_the_field_and_falls_back_with_a_note() -> None:
    doc = _through_json(rig_to_json(custom_rig()))
    doc["camera2"]["fx"] = "wide"
    with pytest.raises(RigRecordError, match=r"fx|number"):
        rig_from_json(doc)
    rig, note = rig_from_mission({"rig": doc})
    assert rig == load_rig() and note is not None and "default rig assumed" in note
    doc2 = _through_json(rig_to_json(custom_rig()))
    doc2["lens_model"] = "fisheye"
    with pytest.raises(RigRecordError, match="lens_model"):
        rig_from_json(doc2)
    doc3 = _through_json(rig_to_json(custom_rig()))
    del doc3["t_G_C2"]  # never silently the default mount
    with pytest.raises(RigRecordError, match=r"missing field.*t_G_C2"):
        rig_from_json(doc3)


def test_older_rig_summaries_still_read(tmp_path: Path) -> None:
    # The summary earlier versions wrote: intrinsics, limits in degrees, speed; no mounts.
    old = {
        "name": "old",
        "camera1": {
            "width": 640,
            "height": 360,
            "fx": 264.0,
            "fy": 264.0,
            "cx": 320.0,
            "cy": 180.0,
        },
        "camera2": {
            "width": 612,
            "height": 512,
            "fx": 580.0,
            "fy": 580.0,
            "cx": 306.0,
            "cy": 256.0,
        },
        "pan_limits_deg": [-60.0, 60.0],
        "tilt_limits_deg": [-22.5, 22.5],
        "settle_s": 5.0,
        "base_speed_m_s": 0.2,
        "slew_deg_s": 30.0,
    }
    rig, note = rig_from_mission({"rig": old})
    assert rig.base_speed_m_s == 0.2 and rig.camera2.width == 612
    assert math.isclose(rig.slew_rad_s, math.radians(30.0))
    assert rig.t_G_C2 == load_rig().t_G_C2 and note is not None and "mounts" in note
    # no rig at all, or junk: the default, said so
    rig0, note0 = rig_from_mission({})
    assert rig0 == load_rig() and note0 is not None
    rig42, note42 = rig_from_mission({"rig": 42})
    assert rig42 == load_rig() and "default rig" in (note42 or "")
    # a rig config mapping (the YAML layout) is exact
    cfg = {
        "name": "yaml-rig",
        "camera1": {"width": 64, "height": 36, "fx": 26.0, "fy": 26.0, "cx": 32.0, "cy": 18.0},
        "camera2": {"width": 60, "height": 50, "fx": 58.0, "fy": 58.0, "cx": 30.0, "cy": 25.0},
        "gimbal": {"settle_s": 1.0},
        "base": {"axial_speed_m_s": 0.5},
    }
    rig2, note2 = rig_from_mission({"rig": cfg})
    assert note2 is None and rig2.base_speed_m_s == 0.5 and rig2.name == "yaml-rig"


def test_mission_json_carries_the_exact_rig(tmp_path: Path) -> None:
    rig = custom_rig()
    write_mission(tmp_path, {"mission_id": "m", "rig": rig_to_json(rig)})
    assert read_mission(tmp_path)["schema"] == "culvert-vision/mission/1"
    assert rig_of_run(tmp_path) == (rig, None)
    (tmp_path / "mission.json").write_text('{"schema": "other/1"}')
    with pytest.raises(ValueError, match="other/1"):
        read_mission(tmp_path)


def _findings_doc(box: list[float]) -> dict:
    return {
        "schema": "culvert-vision/findings/1",
        "mission_id": "m",
        "findings": [
            {"id": "W00-R0", "x_m": 1.0, "clock": 3.0, "box": [0.1, 0.1, 0.3, 0.3]},
            {"id": "W01-R0", "x_m": 2.0, "clock": 9.0, "box": box},
        ],
        "summary": {"status": "completed"},
    }


def test_invalid_findings_are_kept_aside_and_the_error_names_the_key(tmp_path: Path) -> None:
    doc = _findings_doc([0.5, 0.5, 0.2, 0.9])  # empty box: x1 < x0
    with pytest.raises(FindingsWriteError) as err:
        write_findings(tmp_path, doc)
    msg = str(err.value)
    assert "findings.1.box" in msg and FINDINGS_INVALID_JSON in msg
    assert not isinstance(err.value, UserError)  # the program wrote it: a bug, with traceback
    assert not (tmp_path / "findings.json").exists()
    kept = json.loads((tmp_path / FINDINGS_INVALID_JSON).read_text())
    assert kept == doc  # nothing lost
    with pytest.raises(FindingsError, match=FINDINGS_INVALID_JSON):  # the reader points to it
        load_findings(tmp_path)
    # a later valid write succeeds; an earlier attempt's findings are kept, not overwritten
    write_findings(tmp_path, _findings_doc([0.2, 0.2, 0.4, 0.4]))
    doc2 = _findings_doc([0.2, 0.2, 0.5, 0.5])
    doc2["summary"]["status"] = "interrupted"
    write_findings(tmp_path, doc2)
    assert (tmp_path / "findings.completed-1.json").is_file()
    assert load_findings(tmp_path).findings[1].box == (0.2, 0.2, 0.5, 0.5)


def test_a_nan_in_findings_is_refused_and_kept_aside(tmp_path: Path) -> None:
    with pytest.raises(FindingsWriteError, match=r"findings\.1\.box"):
        write_findings(tmp_path, _findings_doc([0.1, float("nan"), 0.3, 0.4]))
    assert not (tmp_path / "findings.json").exists()
    assert (
        json.loads((tmp_path / FINDINGS_INVALID_JSON).read_text())["findings"][1]["box"][1] is None
    )


def test_atomic_and_new_files_never_rewrite_in_place(tmp_path: Path) -> None:
    p = tmp_path / "frames" / "W00.png"
    sha = write_new(p, b"first")
    sha2 = write_new(p, b"second")  # an unjournaled orphan of a killed attempt
    assert sha != sha2 and p.read_bytes() == b"second"
    assert (tmp_path / "frames" / "orphans" / "W00.1.png").read_bytes() == b"first"
    atomic_write_bytes(tmp_path / "x.json", b"{}")
    assert sorted(q.name for q in tmp_path.iterdir()) == ["frames", "x.json"]  # no temp left


def test_journal_after_a_torn_line_starts_fresh_and_reads_back(tmp_path: Path) -> None:
    layout = RunLayout(tmp_path)
    j = Journal(layout.journal)
    j.append("mission_start", 0.0, mission_id="m")
    j.close()
    with layout.journal.open("ab") as fh:
        fh.write(b'{"seq": 2, "type": "obs')  # a kill mid-write
    j = Journal(layout.journal, start_seq=1)
    j.append("resume", 1.5)
    j.close()
    c = read_journal(layout.journal)
    assert [e["type"] for e in c.entries] == ["mission_start", "resume"]
    assert len(c.warnings) == 1 and "line 2" in c.warnings[0]
    assert c.last_seq == 2 and c.last_t_sim == 1.5


def test_layout_paths_stay_inside_the_folder(tmp_path: Path) -> None:
    layout = RunLayout(tmp_path)
    assert layout.frame_rel(3) == "frames/W03.png"
    assert layout.frame_rel(3, "depth.png") == "frames/W03.depth.png"
    assert layout.closeup_rel("S03-1") == "closeups/S03-1.png"
    assert layout.truth_rel("closeups/S03-1.png") == "closeups/S03-1.truth.npz"
    assert layout.truth_rel(layout.frame_rel(3)) == layout.frame_rel(3, "truth.npz")
    assert layout.resolve("../etc/passwd") is None
    assert layout.resolve("frames/W03.png") == (tmp_path / "frames" / "W03.png").resolve()


def test_read_run_of_a_folder_without_journal_or_mission(tmp_path: Path) -> None:
    write_findings(tmp_path, _findings_doc([0.2, 0.2, 0.4, 0.4]))
    run = read_run(tmp_path)
    assert run.rig == load_rig() and run.rig_note is not None
    assert "journal.jsonl not found" in run.notes and "mission.json not found" in run.notes


def test_the_findings_model_reads_the_layouts_schema_id() -> None:
    from culvert_vision.runfolder import FINDINGS_SCHEMA, FindingsFile

    assert FindingsFile().to_json()["schema"] == FINDINGS_SCHEMA


def test_a_write_that_fails_leaves_the_old_file_whole_and_no_temp(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os

    target = tmp_path / "mission.json"
    atomic_write_bytes(target, b"old, whole")

    def power_cut(src: object, dst: object) -> None:
        raise OSError("power cut before the rename")

    monkeypatch.setattr(os, "replace", power_cut)
    with pytest.raises(OSError, match="power cut"):
        atomic_write_bytes(target, b"new, never seen half-written")
    monkeypatch.undo()
    assert target.read_bytes() == b"old, whole"
    assert [p.name for p in tmp_path.iterdir()] == ["mission.json"]
