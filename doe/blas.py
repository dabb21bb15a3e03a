"""BLAS threads during design: one.

The design's linear algebra is many small or memory-bound products (33 x 33
matrices, tall stacks of rows with 33 columns): BLAS threads gain little there,
and on an oversubscribed machine OpenBLAS threads waiting for each other have
been measured to make the first-order stage 20-40 times slower (and the whole
design 2-3 times). threadpoolctl (a dependency for this reason) sets the limit
for every BLAS library loaded in the process, NumPy's and SciPy's alike.
"""

__all__ = ["single_threaded_blas"]


def single_threaded_blas():
    """Context manager limiting BLAS to one thread for its duration."""
    import scipy.linalg  # noqa: F401  (load SciPy's own BLAS now, so that the limit covers it too)
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")
