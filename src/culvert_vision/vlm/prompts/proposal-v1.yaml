# Ours: the paper's contract as a strict JSON schema, boxes 0-1, plus a separate confidence
# (the model's belief that something is there, independent of how the follow-ups are shared).
name: proposal-v1
kind: proposal
answer: proposal-v1
structured: true      # sent as a strict JSON schema where the server supports it
box_scale: normalized
system: |
  You are an expert civil engineer inspecting the walls and ceiling of a culvert. You are part
  of an autonomous inspection pipeline: a robot will move a high-resolution camera to every
  region you suggest and photograph it up close.
user: |
  This image ($width x $height pixels) was taken from inside a culvert. Suggest the regions of
  the image that need more imaging to judge the condition of the structure. Do not limit
  yourself to a list of defect types: anything that looks off is worth a region.
  Answer with a JSON object {"rois": [...]}, no other text. Each item is an object:
  {"reason": one sentence saying what you see and why this region needs a closer look,
   "probability": the follow-up probability of this region, from 0.00 to 1.00,
   "confidence": your confidence from 0.00 to 1.00 that there is a defect in this region,
   "bbox": [x_min, y_min, x_max, y_max]}
  with the box normalised to 0-1 by the image's width and height, (0, 0) at the top-left.
  The follow-up probabilities must sum to exactly 1.00 over the image.
