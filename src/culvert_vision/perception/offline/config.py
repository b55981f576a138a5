"""Settings of the offline proposer and what it reports about a region."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

OFFLINE_MODEL = "offline-anomaly-v1"
APPEARANCE_CUES = ("colour", "bright", "dark", "texture", "lines", "edges")


class OfflineConfig(BaseModel):
    """Settings of the offline proposer. Defaults are scale-free (fractions of the frame,
    robust z-scores), so they carry over between cameras and culverts."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    work_width: int = Field(default=320, ge=32)  # analysis resolution (px); keeps it fast
    z_threshold: float = Field(default=3.0, gt=0)  # robust z above which a pixel is anomalous
    min_area_fraction: float = Field(default=0.0006, gt=0, lt=1)  # smallest component kept
    max_rois: int = Field(default=3, ge=1)  # the paper saw 3-4 ROIs per waypoint
    # A region's score (range-weighted summed excess z per 1000 frame pixels) below which it
    # is not proposed: in the simulated benchmark scenes no region scoring under 2 covered a
    # defect (see benchmarks/offline_proposer.py), and such weak regions only fill slots.
    min_score: float = Field(default=2.0, ge=0)
    # The learned stage (perception/offline/learned.py): regions scoring at least
    # candidate_min_score (up to max_candidates, best first) are scored by the shipped model
    # of P(the region is a defect) from their measurements; those at min_probability or above
    # are proposed, max_rois at most, and the probability is their confidence (an ONNX file
    # run by onnxruntime; a missing or corrupt one is an error naming it). With
    # learned=False, min_score and the logistic fit below decide.
    learned: bool = True
    candidate_min_score: float = Field(default=0.3, ge=0)
    max_candidates: int = Field(default=20, ge=1)
    # min_probability: chosen on generated seeds 2007-2022 (neither trained on nor held out)
    # by tools/offline_training.py operating-point: the lowest threshold whose proposals reach
    # precision 0.73 there (0.73, recall 0.78 at 0.17; 0.65 at the same recall at 0.10).
    min_probability: float = Field(default=0.17, ge=0, le=1)
    select: bool = True  # False: every candidate, unselected (what the training reads)
    merge_gap_fraction: float = Field(default=0.015, ge=0)  # boxes closer than this merge
    max_merged_area_fraction: float = Field(default=0.2, gt=0, le=1)  # unless they grow past
    pad_fraction: float = Field(default=0.01, ge=0)  # margin added around each box
    # A region running more than ring_arc_deg round the wall (a ring joint, an offset) is
    # boxed on its strongest ring_piece_deg of wall, so that its ROI frames the ring.
    ring_arc_deg: float = Field(default=100.0, gt=0)
    ring_piece_deg: float = Field(default=45.0, gt=0, le=360)
    # Two views (the previous waypoint's frame, at most cross_view_max_gap_m behind): each
    # candidate's wall patch is matched with the previous frame's candidates, grown by
    # cross_view_tol_m along and cross_view_tol_rad around (the two placements' noise). A
    # patch of wall that looks off from both counts more; a glint or a reflection moves.
    cross_view: bool = True
    cross_view_max_gap_m: float = Field(default=3.0, gt=0)
    cross_view_tol_m: float = Field(default=0.15, ge=0)
    cross_view_tol_rad: float = Field(default=0.15, ge=0)
    # Under-exposed: linear luminance below dark_floor, or (without depth, where the dark far
    # end of a culvert cannot be told from a dark stain) below dark_relative x the median.
    dark_floor: float = Field(default=0.003, ge=0)
    dark_relative: float = Field(default=0.05, ge=0, lt=1)
    saturated: float = Field(default=0.97, gt=0, le=1)  # all channels above: glare
    # Geometry: residual against the fitted wall above max(base, k * z^2, n * rms) counts.
    wall_residual_base_m: float = Field(default=0.02, gt=0)
    wall_residual_k_per_m: float = Field(
        default=0.008, ge=0
    )  # 3 sigma of stereo per z^2, per pixel
    wall_residual_rms_factor: float = Field(default=4.0, gt=0)
    geometry_max_depth_m: float = Field(default=8.0, gt=0)
    # Rings of wall whose residual, pooled round the culvert, stands off the wall (a joint
    # offset's step, an open joint: 1-3 cm, under the per-patch tolerance); see
    # components._ring_residual. Found apart and added as candidates; the learned stage
    # (trained without them) takes them as it takes the per-patch cue's rings.
    ring_residual: bool = True
    ring_bin_m: float = Field(default=0.05, gt=0)
    ring_context_bins: int = Field(default=6, ge=2)
    ring_min_dev_m: float = Field(default=0.008, gt=0)
    ring_min_arc_deg: float = Field(default=45.0, ge=0, le=360)
    ring_min_px: int = Field(default=20, ge=5)
    # Residuals pooled over larger patches (shallow spalls, low bulges), found apart like
    # the rings (components.pooled_cues).
    pooled_residual: bool = True
    pooled_px: int = Field(default=9, ge=3)
    pooled_min_m: float = Field(default=0.012, gt=0)
    pooled_rms_factor: float = Field(default=2.0, ge=0)
    # Appearance statistics per band of equal depth (0: one set for the frame); beyond
    # appearance_max_depth_m the wall is not judged (the next waypoint sees it closer).
    depth_bins: int = Field(default=6, ge=0)
    patch_px: int = Field(default=5, ge=1)  # colour/lightness judged over patches this wide
    # Appearance cues in use, of: colour, bright, dark, texture, lines (thin dark lines, black-
    # hat), edges (density of strong edges: off by default, it fires on corrugations, joints
    # and water lines as much as on defects; see benchmarks/offline_proposer.py).
    appearance_cues: tuple[str, ...] = ("colour", "bright", "dark", "texture", "lines")
    smooth_px: float = Field(default=1.5, ge=0)  # Gaussian on the anomaly map before thresholding
    score_floor: float = Field(default=0.5, ge=0)  # smoothed excess z a region must reach
    appearance_max_depth_m: float | None = Field(default=14.0, gt=0)
    # Beyond close_range_m a region's score falls as (close_range_m / range)^2: the next
    # waypoint sees it closer (lowered, not dropped, so a lone far anomaly is still reported).
    close_range_m: float | None = Field(default=7.0, gt=0)
    # The wet band along the water line (either side of it, metres): its own statistics, and
    # no texture or line cue there (the edge of the water is no crack).
    waterline_band_m: float = Field(default=0.10, ge=0)
    # Subtract structure that repeats around or along the culvert (corrugations, ring joints,
    # masonry courses, seams) from the texture, line and edge cues.
    suppress_repeats: bool = True
    line_window_px: int = Field(default=7, ge=1)  # thin-line density window (working px)
    # In a photo without depth, thin dark lines are judged along segments this long (working
    # px; 1: by density, as in a culvert): real walls' grain and pores are dark specks, a
    # crack is a dark line (appearance._oriented_lines).
    photo_line_px: int = Field(default=15, ge=1)
    # A photo without depth (``propose IMAGE``, a frame whose depth was ignored): these
    # replace appearance_cues and max_rois when set (None: as in a culvert). A whole photo
    # of a wall holds more than a waypoint's 3 ROIs: 5 find 0.67 of the quay-wall crack
    # boxes of sites h1/k1 where 3 find 0.59 (precision 0.42 / 0.44; every other photo,
    # without the bright and texture cues, site o6 held out: benchmarks/real_proposer.py);
    # dropping those two cues (dry grass, aggregate) did not help, so they stay.
    photo_appearance_cues: tuple[str, ...] | None = None
    photo_max_rois: int | None = Field(default=5, ge=1)
    min_signal_L: float = Field(default=6.0, ge=0)  # raw CIELAB L below which colour is noise
    # Weight taken off coherent straight structure (joints) in the texture and line cues,
    # in a culvert modelled from depth.
    straight_suppression: float = Field(default=1.0, ge=0, le=1)
    outside_light_factor: float = Field(default=3.0, gt=1)  # unranged and this much brighter
    fine_lines: bool = True  # thin dark lines looked for at twice work_width (hairline cracks)
    depth_range_m: tuple[float, float] = (0.3, 20.0)
    fit_points: int = Field(default=2000, ge=100)  # depth points given to the wall fit
    fit_iterations: int = Field(default=200, ge=10)
    seed: int = 0

    def for_photo(self) -> OfflineConfig:
        """The settings a frame without depth is judged with (the photo_* fields applied)."""
        update: dict[str, Any] = {}
        if self.photo_appearance_cues is not None:
            update["appearance_cues"] = self.photo_appearance_cues
        if self.photo_max_rois is not None:
            update["max_rois"] = self.photo_max_rois
        return self.model_copy(update=update) if update else self

    @field_validator("appearance_cues", "photo_appearance_cues")
    @classmethod
    def _known_cues(cls, v: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if v is None:
            return v
        bad = sorted(set(v) - set(APPEARANCE_CUES))
        if bad:
            raise ValueError(f"unknown cue(s) {bad}; known: {', '.join(APPEARANCE_CUES)}")
        return v


@dataclass(frozen=True)
class Anomaly:
    """One anomalous region: box in [0, 1] (x first), its score and what was measured."""

    box: tuple[float, float, float, float]
    score: float
    cues: dict[str, float]  # cue name -> summed excess z over the region
    rationale: str
    measurements: dict[str, Any] = field(default_factory=dict)
    probability: float | None = None  # the learned stage's P(defect), None without it
