"""Process-level performance settings: BLAS threads and the allocator.

BLAS threads. numpy's OpenBLAS starts one thread per core for every matrix
product. Our products are small and our processes already run one per core
(process pools, Dask workers, tests beside training), so extra BLAS threads
only spin against each other: a [192, 170] x [170, 128] product measured
0.56 ms single-threaded and 23 ms with default threads on this loaded 2-core
machine. :func:`limit_threads` caps numpy's BLAS (threadpoolctl) and torch at
one thread; campaign workers, training jobs and the CLI use it.

Allocator.
numpy allocates each large temporary (a [1024, 6, 78] observation batch is
2 MB) with ``mmap``; glibc then returns it to the OS on free, so every step
pays fresh page faults. Raising glibc's mmap and trim thresholds keeps those
pages in the heap and makes a B=1024 world step about 1.5x faster. This is a
process-wide setting, so it is opt-in: the CLI, the trainer and the benchmarks
call :func:`tune_allocator`; library users may call it themselves.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from typing import Any


def limit_threads(threads: int = 1) -> Any:
    """Cap BLAS (numpy, via threadpoolctl) and torch intra-op threads; returns the limiter.

    Keep the returned object alive for as long as the limit should hold (or use it
    as a context manager).
    """
    from threadpoolctl import threadpool_limits

    limiter = threadpool_limits(limits=threads)
    torch = sys.modules.get("torch")  # only if loaded: importing it costs seconds per worker
    if torch is not None:
        torch.set_num_threads(threads)
    return limiter


_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def tune_allocator(mmap_threshold: int = 64 << 20, trim_threshold: int = 256 << 20) -> bool:
    """Raise glibc's mmap/trim thresholds; returns False where glibc is not the allocator."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok_mmap = mallopt(_M_MMAP_THRESHOLD, mmap_threshold) == 1
    ok_trim = mallopt(_M_TRIM_THRESHOLD, trim_threshold) == 1
    return ok_mmap and ok_trim
