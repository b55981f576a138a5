"""The offline proposer: "what looks off" with no model and no network (paper, Limitations).

Two kinds of cue, each scored against the frame's *own* robust background statistics, so
nothing is tuned to one culvert or one defect taxonomy:

- appearance: colour (CIELAB chroma), brightness, texture (local spread) and edge density,
  after undoing the light's falloff with depth (a fitted power law, where depth is given) or
  with a large-scale illumination field (where it is not);
- geometry (depth only): residuals of the surface against the fitted culvert wall
  (:func:`~culvert_vision.geometry.fit_culvert`, :func:`~culvert_vision.geometry.radial_offset`):
  material missing behind the wall (spalling, section loss, open joints) or protruding into the
  culvert (debris, deformation, joint offsets). A cue a VLM does not have. Two more
  residual stages find what is under the per-patch tolerance: rings of wall whose residual,
  pooled round the culvert, stands off their neighbours (a joint offset's 1-3 cm step), and
  residuals pooled over larger patches (shallow spalls); their regions are added where new.

In a culvert (depth, a pose and a wall fit) the scene is modelled first
(:mod:`culvert_vision.perception.offline.wall`): the water plane from where the ranged wall
stops, and for every pixel the surface it shows (wall or water), its range (measured, or
modelled where stereo has holes), its place on the wall and its distance from the water line.
That model is what keeps the usual false alarms out:

- statistics per (range band x wall sector x ranged or not), with the water and the wet band
  along the water line as groups of their own, and no texture or line cue on that band;
- colour and lightness judged with each patch's own sensor noise (the dark far end is noise
  once the falloff is undone) and trusted in proportion to the raw signal;
- daylight through a portal and water that mirrors the far end are not judged at all;
- structure that repeats around the culvert (ring joints, corrugations, masonry courses) or
  along it (seams) is subtracted from the texture and line cues, and straight coherent lines
  (block joints) count less than meandering ones (cracks);
- a region's score falls as (close_range_m / range)^2 beyond close_range_m (the next waypoint
  sees it closer), weak regions (score < min_score) are not proposed, and a geometric ring
  (a joint offset seen on both walls) is proposed once.

Anomalous pixels become connected components, components become boxes, and each box gets a
rationale written from what was measured (colour, size in metres and clock position when
depth places it on the wall, frame-relative words when not).

A region that runs round the culvert (a ring joint, a joint offset) is boxed on one piece of
the ring, where the box's edge lies on the ring: the box of the whole ring is mostly nearer
wall and far interior, and the ROI placed from it would land in front of the joint.

Two views: the mission passes the previous waypoint's frame (``propose(frame, previous=...)``,
at most ``cross_view_max_gap_m`` back). Each candidate's patch of wall (the modelled surface of
its pixels, in the culvert frame S through ``T_S_C1``) is matched with the previous frame's
candidates: a patch that looks off from both waypoints counts more, a glint or a reflection on
the water moves with the lamps and is seen once. The proposal is a function of the two frames
alone (the candidates of the previous one are cached, not remembered), so a resumed mission,
which reads both frames back from its run folder, proposes what an uninterrupted one did.

In a modelled culvert a learned stage then decides (:mod:`culvert_vision.perception.
offline.learned`): every candidate region (up to ``max_candidates``) is described by
:data:`REGION_FEATURES` (cue strengths, wall residual, size, fill, range, place on the wall and
against the water line, how far round the wall it runs, what the previous view saw there) and
a small boosted-tree model, trained on generated scenes only (``tools/offline_training.py``,
scikit-learn) and run by onnxruntime, gives P(the region's wall patch matches a true defect).
Regions at ``min_probability`` or above are proposed, most probable first; P is the ROI's
confidence (calibrated: see the reliability table of ``benchmarks/offline_inspection.py``) and
the follow-up probabilities share it out over the frame. A plain photo (no depth, no wall fit)
is judged by the hand-set score and its logistic fit, as the model has never seen one.

The assessor (:class:`OfflineAssessor`) segments the close-up's centre and decides from the
close-up's own evidence, with a model of its own. Pure numpy/SciPy and onnxruntime; no I/O
beyond reading the shipped model files; deterministic.

Modules: ``config`` (settings, :class:`Anomaly`), ``appearance`` (appearance cues),
``components`` (wall residuals, regions and their measurements), ``features`` (what the
learned stage reads, two views, the choice), ``proposer``, ``assessor``.
"""

from culvert_vision.perception.offline.appearance import (
    GroupIndex,
    colour_name,
    depth_groups,
    grouped_robust_z,
    linear_to_lab,
    robust_z,
    srgb_to_linear,
    wall_groups,
)
from culvert_vision.perception.offline.assessor import CLOSEUP_FEATURES, OfflineAssessor
from culvert_vision.perception.offline.config import (
    APPEARANCE_CUES,
    OFFLINE_MODEL,
    Anomaly,
    OfflineConfig,
)
from culvert_vision.perception.offline.features import (
    REGION_FEATURES,
    _confidence,
    _proposer_model,
    region_features,
    with_views,
)
from culvert_vision.perception.offline.proposer import OfflineProposer, analyse, candidates, select

__all__ = [
    "APPEARANCE_CUES",
    "CLOSEUP_FEATURES",
    "OFFLINE_MODEL",
    "REGION_FEATURES",
    "Anomaly",
    "GroupIndex",
    "OfflineAssessor",
    "OfflineConfig",
    "OfflineProposer",
    "_confidence",
    "_proposer_model",
    "analyse",
    "candidates",
    "colour_name",
    "depth_groups",
    "grouped_robust_z",
    "linear_to_lab",
    "region_features",
    "robust_z",
    "select",
    "srgb_to_linear",
    "wall_groups",
    "with_views",
]
