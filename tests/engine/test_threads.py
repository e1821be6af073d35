"""One BLAS thread in pza-cosim's own processes (orchestration.util.threads)."""
import subprocess
import sys

import numpy as np  # noqa: F401  (loads the BLAS the limits act on)
from threadpoolctl import threadpool_info

from orchestration.util import threads


def _blas_threads():
    return {p["internal_api"]: p["num_threads"] for p in threadpool_info()
            if p["user_api"] == "blas"}


def test_the_context_limits_and_restores():
    before = _blas_threads()
    assert before, "numpy's BLAS was not found by threadpoolctl"
    with threads.blas_threads(1):
        assert set(_blas_threads().values()) == {1}
    assert _blas_threads() == before


def test_a_worker_runs_one_blas_thread():
    code = ("import numpy, threadpoolctl\n"
            "from orchestration.util.threads import worker_init\n"
            "worker_init()\n"
            "print(sorted({p['num_threads'] for p in threadpoolctl.threadpool_info() "
            "if p['user_api'] == 'blas'}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={"OPENBLAS_NUM_THREADS": "2", "PATH": "/usr/bin"})
    assert out.stdout.strip() == "[1]"
