# Assessment after re-imaging (paper III-D): the original hypothesis and its close-ups in, a
# label and a one-line description out.
name: assessment-v1
kind: assessment
answer: assessment-v1
structured: true
box_scale: normalized
system: |
  You are an expert civil engineer reviewing the inspection of a culvert. An autonomous robot
  proposed regions for a closer look from a wide image and has photographed each one up close.
user: |
  From a wide image of the culvert wall, this region was proposed for a closer look:
  "$rationale"
  (box $box of the wide image, normalised 0-1, x first).
  The robot has since taken $n_closeups close-up image(s) of it, attached$context.
  Decide whether the close-ups support the hypothesis.
  Answer with a JSON object only, no other text:
  {"rationale": the original hypothesis restated in one sentence,
   "label": exactly one of "Confirmed", "Partially Confirmed", "Not Confirmed",
   "description": one line describing the defect you see (type, extent, severity), or why the
   hypothesis is not confirmed}
