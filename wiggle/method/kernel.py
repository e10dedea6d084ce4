"""The wiggling method end to end, one implementation for the batch and the live path.

Perturbations ``p`` (eq. 1) -> sliding-window covariance (eq. 2) -> stiffness, compliance
axes and principal frame (eqs. 3-5). :func:`stiffness_batch` serves ``wiggle compute``;
:class:`LiveStiffness` serves the live loop of ``wiggle record``, one sample at a time in
O(1). Both run the same covariance scheme (the same additions in the same order) and the
same eq. 5; the eigen step is the vectorised closed-form solver in batch and LAPACK on the
single 3x3 live, so the two give the same ``K`` on the same samples to rounding (1e-12).
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from wiggle.method.covariance import BlockCovariance, StreamingCovariance, first_window_covariance
from wiggle.method.stiffness import (
    WORK_ROWS,
    StiffnessBatch,
    StiffnessSample,
    batch_rows,
    empty_batch,
    fill_warm_up,
    stiffness_from_components,
    stiffness_sample,
)
from wiggle.params import MethodParams

#: Rows per piece of :func:`stiffness_batch` on two or more threads (rounded down to whole
#: windows). Pieces this large spill from L2 to L3, but each numpy call then runs long
#: enough that the threads rarely wait for the GIL between calls; measured with
#: ``benchmarks/compute.py``, 32k rows beat 8k by about 1.4x on two threads.
PIECE_ROWS = 1 << 15

#: Rows per piece on one thread, which queues for the GIL with no other kernel thread:
#: half the work buffer, and 13% less time for the kernel alone (1e6 rows, medians of 9
#: interleaved runs: 0.309 s against 0.356 s with 32k rows); in ``compute``, beside its
#: read, append and hash threads, 5-9% less end to end.
PIECE_ROWS_ONE_THREAD = 1 << 14

#: Fewest rows per thread worth the threads' start-up: one piece.
MIN_ROWS_PER_THREAD = PIECE_ROWS


def piece_rows_for(threads: int) -> int:
    """Rows per piece (before rounding to whole windows) for a kernel on ``threads`` threads."""
    return PIECE_ROWS_ONE_THREAD if threads <= 1 else PIECE_ROWS


def default_threads(n: int, spare: int = 0) -> int:
    """Threads for ``n`` rows: the CPUs this process may use less ``spare`` (kept for other
    work, such as ``compute``'s reads, writes and hash), at least one; one per piece at most."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(cpus - spare, n // MIN_ROWS_PER_THREAD))


def piece_step(window: int, piece_rows: int) -> int:
    """Rows per piece of the kernel: ``piece_rows`` rounded down to whole windows (at
    least one). A caller's chunks of a whole number of pieces (after the window before
    them) leave no short piece, whose numpy calls cost as much as a full one's."""
    return max(1, piece_rows // window) * window


def stiffness_batch(
    p: np.ndarray,
    window: int,
    method: MethodParams,
    threads: int | None = None,
    *,
    piece_rows: int | None = None,
) -> StiffnessBatch:
    """The method on whole arrays.

    Parameters
    ----------
    p : (N, 3) perturbations x - x_m in m, base frame.
    window : L, window length in samples.
    method : method parameters.
    threads : worker threads (default :func:`default_threads`). numpy releases the GIL in
        its array operations, so pieces of the array computed in threads run in parallel;
        each piece starts at a multiple of L with the L samples before it, so the rows are
        exactly those of one pass.
    piece_rows : rows per piece (rounded down to whole windows, at least one); default
        :func:`piece_rows_for` the threads. A tuning knob: the rows do not depend on it.

    Returns
    -------
    StiffnessBatch with N rows; rows ``i < L-1`` are warm-up (``K = K_max I``, not valid).

    Notes
    -----
    Each piece of rows goes from samples to outputs without leaving the cache: its
    covariances (:class:`~wiggle.method.covariance.BlockCovariance`) are computed component-major
    straight into the eigen step's input, and each output array is written once. Callers
    that compute chunk after chunk keep one :class:`BatchKernel` instead (its buffers and
    threads are reused).
    """
    p = np.asarray(p, dtype=np.float64)
    n = p.shape[0]
    threads = default_threads(n) if threads is None else max(1, threads)
    with BatchKernel(window, method, threads, piece_rows=piece_rows) as kernel:
        return kernel(p, empty_batch(n))


class BatchKernel:
    """:func:`stiffness_batch` for chunk after chunk: scratch buffers and worker threads
    are made once and reused (fresh arrays of this size are fresh mappings, whose page
    faults cost more than the arithmetic).

    Parameters
    ----------
    window : L, window length in samples.
    method : method parameters.
    threads : worker threads (at least 1).
    piece_rows : rows per piece (see :func:`stiffness_batch`); default
        :func:`piece_rows_for` the threads. :attr:`step` is the piece in rows, whole windows.

    Use as a context manager (the threads end on exit), or call :meth:`close`.
    """

    def __init__(
        self, window: int, method: MethodParams, threads: int, *, piece_rows: int | None = None
    ) -> None:
        self.window, self.method = window, method
        self.threads = max(1, threads)
        if piece_rows is None:
            piece_rows = piece_rows_for(self.threads)
        self.step = piece_step(window, piece_rows)
        self._scratch: dict[int, tuple[BlockCovariance, np.ndarray, np.ndarray]] = {}
        self._pool = ThreadPoolExecutor(max_workers=self.threads) if self.threads > 1 else None

    def __enter__(self) -> BatchKernel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """End the worker threads."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def _buffers(self, slot: int, rows: int) -> tuple[BlockCovariance, np.ndarray, np.ndarray]:
        have = self._scratch.get(slot)
        if have is None or have[1].shape[1] < rows:
            have = (
                BlockCovariance(self.window, rows),
                np.empty((6, rows)),
                np.empty((WORK_ROWS, rows)),
            )
            self._scratch[slot] = have
        return have

    def __call__(self, p: np.ndarray, out: StiffnessBatch, from_row: int = 0) -> StiffnessBatch:
        """The method on (N, 3) perturbations ``p`` (m), written into ``out`` (N rows,
        C-contiguous, e.g. :func:`~wiggle.method.stiffness.batch_rows` of a reused batch).

        Rows before ``from_row`` (at most L) are not written: a caller whose chunk starts
        with the L samples before it (to complete the windows at its start) discards
        them. The other rows are the same bits either way.
        """
        p = np.asarray(p, dtype=np.float64)
        n = p.shape[0]
        L, method, step = self.window, self.method, self.step
        if not 0 <= from_row <= L:
            raise ValueError(f"from_row must be in [0, {L}], got {from_row}")
        if from_row < L - 1:
            fill_warm_up(batch_rows(out, from_row, min(L - 1, n)), method)
        if n < L:
            return out
        # Row L-1 (the first full window) is block 0 alone; pieces of whole blocks follow it.
        starts = list(range(L, n, step))
        if from_row < L:
            first = np.empty((6, 1))
            first[:, 0] = first_window_covariance(p[:L])
            stiffness_from_components(
                first, method, np.empty((WORK_ROWS, 1)), batch_rows(out, L - 1, L)
            )
        if not starts:
            return out
        threads = min(self.threads, len(starts)) if self._pool is not None else 1
        rows = min(step, n - L)

        def run(slot: int, share: list[int]) -> None:
            # Each thread its own buffers, reused piece after piece and call after call.
            covariance, cov, work = self._buffers(slot, rows)
            for lo in share:
                hi = min(lo + step, n)
                c = covariance(p[lo - L : hi], cov[:, : hi - lo])
                stiffness_from_components(c, method, work, batch_rows(out, lo, hi))

        if threads == 1:
            run(0, starts)
            return out
        # Contiguous shares, so that each thread walks through memory in order.
        bounds = np.linspace(0, len(starts), threads + 1).astype(int)
        assert self._pool is not None
        futures = [
            self._pool.submit(run, k, starts[a:b])
            for k, (a, b) in enumerate(itertools.pairwise(bounds))
        ]
        for f in futures:
            f.result()
        return out


class LiveStiffness:
    """The method one sample at a time (the live loop).

    Parameters
    ----------
    window : L, window length in samples.
    method : method parameters.
    """

    def __init__(self, window: int, method: MethodParams) -> None:
        self.method = method
        self._cov = StreamingCovariance(window)

    @property
    def window(self) -> int:
        """L, the window length in samples."""
        return self._cov.window

    def push(self, p: np.ndarray) -> StiffnessSample:
        """Add one perturbation (3,) in m, base frame; the method's output for it."""
        return stiffness_sample(
            self._cov.push_values(float(p[0]), float(p[1]), float(p[2])), self.method
        )
