"""Exports of a run folder for other tools: MCAP with Foxglove schemas (:mod:`.mcap_run`)."""
