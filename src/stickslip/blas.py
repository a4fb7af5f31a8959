"""One BLAS thread for the package's floating-point work, so that its numbers do not depend on
the machine's thread count.

OpenBLAS (and MKL) split a dot product, a matrix-vector product or a least-squares solve into
per-thread partial sums whose number follows the thread count, and floating-point addition is
not associative: the same solve gave masses differing in the last bits with 1 and 2 threads.
The Fokker-Planck solves call BLAS in SuperLU's supernodes, GMRES's orthogonalisation, the
Anderson mixing and in norms; all of them run under :func:`single_blas_thread`.
"""

from __future__ import annotations

import functools

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread"]


def single_blas_thread(func):
    """Decorate ``func`` to run with every loaded BLAS library limited to one thread.

    The previous limits are restored on return (also on an exception); nested calls are
    harmless.
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return func(*args, **kwargs)

    return wrapper
