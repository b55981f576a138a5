"""From camera-1 observations to enriched ROIs: depth fusion of boxes (paper III-A) and the
offline proposers."""
