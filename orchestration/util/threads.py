"""One BLAS thread in the processes pza-cosim runs co-simulations in.

numpy's OpenBLAS starts a thread per core and lets the threads spin after each threaded call.
The references' block products (:mod:`orchestration.paper.references`) are large enough to be
threaded, and the FMUs (which run in the same process) make many small numpy calls in between:
with two worker processes on two cores the spinning threads took the cores from the other
worker (docs/performance.md, section 5b, has the figures).  :mod:`threadpoolctl` sets the limit
at run time, after numpy is loaded, in the CLI's own process and in every worker; a program
that calls :func:`orchestration.tools.reproduce.reproduce` with ``workers=1`` gets the limit for the
duration of the call only.
"""
from __future__ import annotations

from orchestration.util import interrupts

__all__ = ["blas_threads", "limit_blas_threads", "worker_init"]


def blas_threads(n: int = 1):
    """A context manager (and an immediate limit) of ``n`` BLAS/OpenMP threads in this process
    (:func:`threadpoolctl.threadpool_limits`); leaving it restores the previous numbers."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=n)


def limit_blas_threads(n: int = 1) -> None:
    """Limit this process to ``n`` BLAS/OpenMP threads for good (a process of our own)."""
    blas_threads(n)


def worker_init() -> None:
    """The initializer of pza-cosim's worker processes: Ctrl-C outside FMU code only
    (:func:`orchestration.util.interrupts.install`) and one BLAS thread."""
    interrupts.install()
    limit_blas_threads()
