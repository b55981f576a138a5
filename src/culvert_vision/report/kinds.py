"""Moved to :mod:`culvert_vision.core.kinds` (the run folder's findings name their kind too);
this name stays for existing importers."""

from culvert_vision.core.kinds import KIND_KEYWORDS, KINDS, kind_of, kind_of_text

__all__ = ["KINDS", "KIND_KEYWORDS", "kind_of", "kind_of_text"]
