"""Moved to :mod:`culvert_vision.core.kinds` (the run folder's findings name their kind too);
this name stays for existing importers."""

from culvert_vision.core.kinds import KEYWORD_KINDS, KIND_KEYWORDS, kind_of, kind_of_text

__all__ = ["KEYWORD_KINDS", "KIND_KEYWORDS", "kind_of", "kind_of_text"]
