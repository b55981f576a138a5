# Condition coding of culvert findings: the closed defect vocabulary, its AASHTO element/defect
# and NASSCO PACP codes, the condition-state thresholds, PACP grades and the rules behind the
# suggested culvert ratings.
#
# Sources (every number below is taken from, or modelled on, these; CHECK THEM AGAINST THE
# MANUALS YOUR AGENCY USES before relying on a state or a rating: they were transcribed for a
# research prototype, not copied from licensed text, and editions differ):
#   - AASHTO Manual for Bridge Element Inspection (MBEI), 2nd ed. 2019 with 2022 interim
#     revisions: culvert elements 240 (steel), 241 (reinforced concrete), 244 (masonry); defects
#     1000, 1010, 1020, 1080, 1090, 1120, 1130, 1190, 1610, 1620, 1640, 1900, 4000, 6000, 7000;
#     crack widths for RC (insignificant < 0.012 in, moderate 0.012-0.05 in, wide > 0.05 in);
#     spalls: CS2 <= 1 in deep or <= 6 in across, CS3 beyond either.
#   - FHWA Specifications for the National Bridge Inventory (SNBI), 2022: culvert condition
#     rating B.C.04 (formerly NBI item 62), 0-9.
#   - NYSDOT Bridge Inspection Manual (2017 with later revisions): the 1-7 rating scale
#     (7 new, 5 minor deterioration, 3 serious deterioration, 1 potentially hazardous).
#   - NASSCO Pipeline Assessment Certification Program (PACP) 7: observation codes, structural
#     and O&M grades 1-5, the quick rating.
#
# An agency loads its own file with `culvert-vision report RUN --condition-config FILE` (the same
# keys); unknown keys are an error, so a typo cannot silently fall back to these values.
name: aashto-mbei-2019
sources:
  aashto: AASHTO Manual for Bridge Element Inspection, 2nd ed. (2019) with 2022 interims
  nbi: FHWA Specifications for the National Bridge Inventory (2022), item B.C.04 (NBI item 62)
  nysdot: NYSDOT Bridge Inspection Manual, culvert rating scale 1-7
  pacp: NASSCO PACP version 7
verify_note: >-
  Thresholds, codes and rating rules transcribed for a prototype; check against the manuals
  before use. Ratings are suggestions for the inspector, never an inspection result.

# Elements: AASHTO culvert element per barrel material; quantities are barrel length.
elements:
  corrugated_metal: {element: 240, name: Steel Culvert}
  concrete: {element: 241, name: Reinforced Concrete Culvert}
  stone_masonry: {element: 244, name: Masonry Culvert}

# Measurement: where the close-up's resolution ends.
measurement:
  crack_min_width_px: 1.5       # narrower than this: "below resolution: < X mm", ROI flagged
  crack_contrast: 0.9           # fraction of the wall's brightness missing in an open crack
  min_crack_length_mm: 30       # shorter dark ridges are texture, not cracks
  width_rel_uncertainty: 0.15   # relative uncertainty of a resolved width (plus 0.5 px)
  size_rel_uncertainty: 0.10    # of region sizes (plus 2 px at the region's scale)

# The closed vocabulary. Each kind: per material (or `any`) the AASHTO defect, the PACP code
# (orientation-dependent for cracks), the PACP grade, and the condition-state rule.
# Rules: `by` names the measured quantity (width_mm, depth_mm, across_mm, deflection_mm) with
# upper bounds of CS1, CS2, CS3 (`limits`); observations raise the state (`raise_to`);
# `default` is the state when nothing decides (no measurement, no observation).
kinds:
  rust_staining:
    phrase: rust staining
    defects:
      corrugated_metal: {defect: 1000, name: Corrosion, pacp: SCP, grade: 2}
      concrete: {defect: 1120, name: Efflorescence/Rust Staining, pacp: SRC, grade: 3}
      stone_masonry: {defect: 1120, name: Efflorescence/Rust Staining, pacp: DAE, grade: 2}
    state: {default: 2, raise_to: {section_loss: 3, rust_in_deposit: 3, perforation: 4, structural_review: 4}}
  corrosion_section_loss:
    phrase: corrosion with section loss
    defects:
      any: {defect: 1000, name: Corrosion, pacp: SCP, grade: 4}
    state: {default: 3, raise_to: {perforation: 4, soil_visible: 4, structural_review: 4}}
    grade_raise: {perforation: 5, soil_visible: 5}
  spalling:
    phrase: spalling
    defects:
      concrete: {defect: 1080, name: Delamination/Spall/Patched Area, pacp: SAV, grade: 3}
      stone_masonry: {defect: 1620, name: Split/Spall, pacp: SAV, grade: 3}
      corrugated_metal: {defect: 7000, name: Damage, pacp: SAV, grade: 3}
    # CS2: <= 25 mm (1 in) deep and <= 150 mm (6 in) across; CS3 beyond either.
    state: {default: 2, by: [depth_mm, across_mm], limits: {depth_mm: [0, 25, .inf], across_mm: [0, 150, .inf]}, raise_to: {rebar_visible: 3, rebar_section_loss: 3, structural_review: 4}}
    pacp_raise: {rebar_visible: SRV, rebar_section_loss: SRC}
  exposed_rebar:
    phrase: exposed reinforcement
    defects:
      any: {defect: 1090, name: Exposed Rebar, pacp: SRV, grade: 4}
    state: {default: 2, raise_to: {rebar_section_loss: 3, structural_review: 4}}
    pacp_raise: {rebar_section_loss: SRC}
  cracking:
    phrase: cracking
    defects:
      concrete: {defect: 1130, name: Cracking (RC), pacp: C, grade: 2}
      stone_masonry: {defect: 1610, name: Mortar Breakdown, pacp: C, grade: 2}
      corrugated_metal: {defect: 1010, name: Cracking (steel), pacp: C, grade: 4}
    # RC 1130: insignificant < 0.3 mm (0.012 in), moderate 0.3-1.3 mm (0.05 in), wide beyond.
    state: {default: 2, by: [width_mm], limits: {width_mm: [0.3, 1.3, .inf]}, raise_to: {active_water: 3, structural_review: 4}}
    # PACP: cracks C + L/C/M/S by orientation; fractures (visibly open, > 1.3 mm) F + L/C/M.
    fracture_above_mm: 1.3
  efflorescence:
    phrase: efflorescence
    defects:
      concrete: {defect: 1120, name: Efflorescence/Rust Staining, pacp: DAE, grade: 2}
      stone_masonry: {defect: 1120, name: Efflorescence/Rust Staining, pacp: DAE, grade: 2}
      corrugated_metal: {defect: 1000, name: Corrosion, pacp: DAE, grade: 2}
    state: {default: 2, raise_to: {heavy_build_up: 3, rust_in_deposit: 3, structural_review: 4}}
  seepage_wet_staining:
    phrase: seepage with wet staining
    defects:
      concrete: {defect: 1120, name: Efflorescence/Rust Staining, pacp: IS, grade: 2}
      stone_masonry: {defect: 1120, name: Efflorescence/Rust Staining, pacp: IS, grade: 2}
      corrugated_metal: {defect: 1000, name: Corrosion, pacp: IS, grade: 2}
    state: {default: 2, raise_to: {active_water: 3, soil_visible: 4}}
    pacp_raise: {active_water: IW}
    grade_raise: {active_water: 3}
  joint_separation:
    phrase: joint separation
    defects:
      corrugated_metal: {defect: 1020, name: Connection, pacp: JSM, grade: 1}
      any: {defect: 1900, name: Distortion, pacp: JSM, grade: 1}
    # Gap (mm), measured from the close-up as a crack width is (a dark band across the barrel;
    # under 1.5 px "below resolution"). Source: agency values modelled on state culvert manuals'
    # joint-separation ratings for concrete pipe and masonry joints (the MBEI gives no gap
    # widths for 1900/1610: it leaves them to the inspector). CHECK AGAINST YOUR MANUAL.
    state: {default: 2, by: [width_mm], limits: {width_mm: [6, 25, 75]}, raise_to: {soil_visible: 4}}
    pacp_by_width: {limit_mm: 25, above: JSL}
    grade_raise: {soil_visible: 4}
  joint_offset:
    phrase: joint offset
    defects:
      corrugated_metal: {defect: 1020, name: Connection, pacp: JOM, grade: 1}
      any: {defect: 4000, name: Settlement, pacp: JOM, grade: 1}
    # Offset (mm) of one side proud of the other: the same agency values (CHECK THEM). The
    # close-up measures the gap of an offset joint, not the step's depth (a photometric step
    # needs stereo), so the state stays at the default unless a depth is given.
    state: {default: 3, by: [depth_mm], limits: {depth_mm: [6, 25, 75]}, raise_to: {soil_visible: 4}}
    pacp_by_depth: {limit_mm: 25, above: JOL}
    grade_raise: {soil_visible: 4}
  deformation:
    phrase: deformation
    defects:
      any: {defect: 1900, name: Distortion, pacp: D, grade: 3}
    # Deflection of the wall (mm) inward: agency values, about 2 %, 5 % and 10 % of 1.2 m.
    state: {default: 2, by: [depth_mm], limits: {depth_mm: [25, 60, 120]}, raise_to: {structural_review: 4}}
  mortar_breakdown:
    phrase: mortar breakdown
    defects:
      any: {defect: 1610, name: Mortar Breakdown, pacp: MM, grade: 3}
    state: {default: 2, raise_to: {missing_stone: 3, structural_review: 4}}
  split_stone:
    phrase: split or spalled stone
    defects:
      any: {defect: 1620, name: Split/Spall, pacp: SAV, grade: 3}
    state: {default: 2, by: [depth_mm, across_mm], limits: {depth_mm: [0, 25, .inf], across_mm: [0, 150, .inf]}}
  displaced_stone:
    phrase: displaced stone
    defects:
      any: {defect: 1640, name: Masonry Displacement, pacp: DB, grade: 4}
    state: {default: 3, raise_to: {missing_stone: 3, structural_review: 4}}
    pacp_raise: {missing_stone: MB}
    grade_raise: {missing_stone: 5}
  abrasion:
    phrase: abrasion
    defects:
      any: {defect: 1190, name: Abrasion/Wear, pacp: SRI, grade: 2}
    state: {default: 2, raise_to: {rebar_visible: 3, section_loss: 3}}
  settlement:
    phrase: settlement
    defects:
      any: {defect: 4000, name: Settlement, pacp: D, grade: 4}
    state: {default: 3, raise_to: {structural_review: 4}}
  scour:
    phrase: scour
    defects:
      any: {defect: 6000, name: Scour, pacp: SMW, grade: 4}
    state: {default: 3, raise_to: {structural_review: 4}}
  impact_damage:
    phrase: damage
    defects:
      any: {defect: 7000, name: Damage, pacp: B, grade: 4}
    state: {default: 2, raise_to: {structural_review: 4}}
  # Operations and maintenance observations: coded for PACP, not counted in element states.
  debris_invert:
    phrase: debris on the invert
    defects:
      any: {defect: null, name: Deposits (O&M), pacp: DSF, grade: 2}
    state: null
  ice_invert:
    phrase: ice on the invert
    defects:
      any: {defect: null, name: Obstacle (O&M), pacp: OBZ, grade: 2}
    state: null

# PACP: which codes are structural (the rest are O&M) for the separate quick ratings.
pacp_structural_prefixes: [C, F, B, H, D, J, S, M, X]
pacp_om_codes: [DAE, DSF, OBZ, IS, IW, ID, IR, IG]

# Suggested culvert ratings from the element quantities (share of inspected barrel length in
# each state). The first rule whose condition holds wins; its text is shown with the rating.
# Keys: worst (the worst state present), cs3_share / cs4_share (fractions of barrel length).
nbi_rules:
  - {if: {worst: 4, cs4_share_above: 0.10}, rating: 2, why: "severe defects (CS4) over more than 10 % of the barrel"}
  - {if: {worst: 4}, rating: 3, why: "a severe defect (CS4) warrants structural review"}
  - {if: {worst: 3, cs3_share_above: 0.10}, rating: 4, why: "poor (CS3) defects over more than 10 % of the barrel"}
  - {if: {worst: 3}, rating: 5, why: "isolated poor (CS3) defects, structure functioning as designed"}
  - {if: {worst: 2, cs2_share_above: 0.25}, rating: 6, why: "fair (CS2) defects over more than a quarter of the barrel"}
  - {if: {worst: 2}, rating: 7, why: "minor, fair (CS2) defects only"}
  - {if: {}, rating: 8, why: "no defects beyond CS1 found"}
# NYSDOT 1-7 from the same facts (7 new, 5 minor deterioration, 3 serious deterioration,
# 1 potentially hazardous; even numbers between).
nysdot_rules:
  - {if: {worst: 4, cs4_share_above: 0.10}, rating: 2, why: "severe deterioration over much of the barrel"}
  - {if: {worst: 4}, rating: 3, why: "serious deterioration: not functioning as originally designed"}
  - {if: {worst: 3, cs3_share_above: 0.10}, rating: 3, why: "serious deterioration over more than 10 % of the barrel"}
  - {if: {worst: 3}, rating: 4, why: "deterioration between minor and serious"}
  - {if: {worst: 2}, rating: 5, why: "minor deterioration, functioning as designed"}
  - {if: {}, rating: 6, why: "no deterioration beyond CS1 found"}
