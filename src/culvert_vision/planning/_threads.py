"""One BLAS thread while planning.

SciPy's L-BFGS-B runs tiny (3-variable) BLAS calls; a multi-threaded OpenBLAS wakes its
threads for each of them, which made one refinement 25x slower on a busy 2-core machine
(25 ms instead of 1 ms for a trivial problem). The planner's numpy work is elementwise and
gains nothing from BLAS threads either, so planning runs with BLAS limited to one thread.
"""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext
from functools import lru_cache
from typing import Any


@lru_cache(maxsize=1)
def _controller() -> Any:
    """threadpoolctl's view of the loaded BLAS libraries (built once: ~20 ms), or None."""
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # optional at run time: planning still works, only slower
        return None
    return ThreadpoolController()


def single_blas_thread() -> AbstractContextManager[Any]:
    """Context manager limiting BLAS to one thread (a no-op without threadpoolctl)."""
    c = _controller()
    return nullcontext() if c is None else c.limit(limits=1, user_api="blas")
