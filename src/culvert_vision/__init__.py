"""culvert-vision: language-in-the-loop robotic inspection of culverts.

The core (``geometry``, ``perception``, ``planning``, the controller's transitions in
``mission``) is pure numpy/SciPy; ``sim``, ``vlm`` backends, ``report`` and ``ros2`` are
adapters at the rim. Nothing here runs at import time.
"""

__version__ = "0.1.0"
