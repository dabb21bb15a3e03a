"""BLAS threads during design: one, when threadpoolctl is installed.

The design's linear algebra is many small or memory-bound products (33 x 33
matrices, tall stacks of rows with 33 columns): BLAS threads gain little there,
and on an oversubscribed machine OpenBLAS threads waiting for each other have
been measured to make the first-order stage 20-40 times slower. threadpoolctl is
optional: without it this is a no-op.
"""

import contextlib

__all__ = ["single_threaded_blas"]


def single_threaded_blas():
    """Context manager limiting BLAS to one thread (``threadpoolctl``), or doing nothing."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    import scipy.linalg  # noqa: F401  (load SciPy's own BLAS now, so that the limit covers it too)

    return threadpool_limits(limits=1, user_api="blas")
