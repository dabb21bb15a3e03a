"""BLAS threads during design: one.

The design's linear algebra is many small or memory-bound products (33 x 33
matrices, tall stacks of rows with 33 columns): BLAS threads gain little there,
and on an oversubscribed machine OpenBLAS threads waiting for each other have
been measured to make the first-order stage 20-40 times slower (and the whole
design 2-3 times). The limit uses threadpoolctl when it is installed; otherwise
it calls the OpenBLAS libraries loaded in the process (NumPy's and SciPy's
wheels ship their own) through ctypes; where neither works it does nothing.
"""

import contextlib
import ctypes
import os

__all__ = ["single_threaded_blas"]

_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
            "openblas_set_num_threads64_", "openblas_set_num_threads")
_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
            "openblas_get_num_threads64_", "openblas_get_num_threads")


def _loaded_openblas():
    """(get, set) function pairs of every OpenBLAS library mapped in this process (Linux)."""
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f
                     if len(line.split()) >= 6 and "openblas" in os.path.basename(line.split()[-1]).lower()}
    except OSError:
        return []
    pairs = []
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in zip(_GETTERS, _SETTERS):
            try:
                get, set_ = getattr(lib, get_name), getattr(lib, set_name)
            except AttributeError:
                continue
            get.restype, get.argtypes = ctypes.c_int, []
            set_.restype, set_.argtypes = None, [ctypes.c_int]
            pairs.append((get, set_))
            break
    return pairs


@contextlib.contextmanager
def _openblas_limit(n):
    pairs = _loaded_openblas()
    before = [get() for get, _ in pairs]
    for _, set_ in pairs:
        set_(n)
    try:
        yield
    finally:
        for (_, set_), k in zip(pairs, before):
            set_(k)


def single_threaded_blas():
    """Context manager limiting BLAS to one thread (threadpoolctl, or OpenBLAS via ctypes)."""
    import scipy.linalg  # noqa: F401  (load SciPy's own BLAS now, so that the limit covers it too)

    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return _openblas_limit(1)
    return threadpool_limits(limits=1, user_api="blas")
