"""Benchmark of the stiffness kernel and of ``wiggle compute``, beside their baselines.

Run: ``.venv/bin/python benchmarks/compute.py [--samples 1000000] [--repeat 5]``

Measured in one run, on the same random session (100 Hz, L = 100):

- naive: a per-sample Python loop, ``np.cov`` + ``np.linalg.eigh`` per window, then K, axes
  and frame as the others (timed on a subset, reported per sample);
- numpy baseline: cumulative-sum covariance + batched ``np.linalg.eigh`` + einsum rebuild,
  the straightforward vectorised implementation;
- kernel: ``wiggle.method.kernel.stiffness_batch`` (windowed covariance -> K, axes, frames), with
  its default threads (one per CPU, here 2) and, as "kernel, 1 thread", on one;
- end to end: ``wiggle.compute.compute_profile`` (read session .h5, compute, write profile .h5);
- I/O floor: what ``compute`` cannot avoid, on the same files: read ``t``, ``marker`` and
  ``ee`` of the session with h5py, chunk by chunk as ``compute`` does, and write arrays of
  the profile's size (every dataset, same dtypes) into a fresh HDF5 file as
  ``ProfileWriter`` writes them; end to end is printed as a multiple of it, and of the
  floor written by h5py (chunked, with and without its chunk cache);
- streaming: ``wiggle.method.kernel.LiveStiffness.push``, per sample (the live loop's cost);
- memory: ``wiggle compute`` in a fresh process on a ``--rss-samples`` session (default
  1e7), its peak RSS (``VmHWM`` of the child), beside the same process importing the
  package and doing nothing (the floor).

Times are medians over ``--repeat`` runs; ratios are baseline time / our time.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from wiggle.compute import CHUNK_SAMPLES, compute_profile
from wiggle.files import h5format
from wiggle.files.profile import DEFAULT_CHUNK_ROWS as PROFILE_CHUNK_ROWS
from wiggle.files.session import Samples, Session, SessionInfo, write_session
from wiggle.method.kernel import LiveStiffness, default_threads, stiffness_batch
from wiggle.method.stiffness import compliance_semi_axes, stiffness_gain
from wiggle.params import Params


def naive(p: np.ndarray, window: int, params: Params) -> np.ndarray:
    """Per-sample loop: np.cov + eigh on each full window, then K, axes and frame.

    The same three outputs as the kernel and the numpy baseline; K is returned.
    """
    m = params.method
    n = len(p)
    out = np.empty((n, 3, 3))
    axes = np.empty((n, 3))
    frames = np.empty((n, 3, 3))
    for i in range(n):
        if i < window - 1:
            out[i] = m.k_max_n_per_m * np.eye(3)
            axes[i] = m.sigma_min_m
            frames[i] = np.eye(3)
            continue
        cov = np.cov(p[i - window + 1 : i + 1].T, bias=True)
        lam, q = np.linalg.eigh(cov)
        gamma = stiffness_gain(np.sqrt(np.maximum(lam, 0)), m)
        out[i] = (q * gamma) @ q.T
        axes[i] = compliance_semi_axes(gamma[::-1], m)
        frame = q[:, ::-1].copy()
        if np.linalg.det(frame) < 0:
            frame[:, 2] = -frame[:, 2]
        frames[i] = frame
    return out


def numpy_baseline(p: np.ndarray, window: int, params: Params) -> tuple[np.ndarray, ...]:
    """Vectorised: cumulative sums of p and p p^T, batched eigh, einsum rebuild, axes and frames."""
    m = params.method
    n = len(p)
    s1 = np.cumsum(np.concatenate([np.zeros((1, 3)), p]), axis=0)
    outer = np.einsum("ni,nj->nij", p, p)
    s2 = np.cumsum(np.concatenate([np.zeros((1, 3, 3)), outer]), axis=0)
    w1 = (s1[window:] - s1[:-window]) / window
    w2 = (s2[window:] - s2[:-window]) / window
    cov = w2 - np.einsum("ni,nj->nij", w1, w1)
    lam, q = np.linalg.eigh(cov)
    gamma = stiffness_gain(np.sqrt(np.maximum(lam, 0)), m)
    k = np.einsum("nik,nk,njk->nij", q, gamma, q)
    axes = compliance_semi_axes(gamma[:, ::-1], m)
    frame = q[:, :, ::-1]
    frame[:, :, 2] *= np.sign(np.linalg.det(frame))[:, None]
    full = np.empty((n, 3, 3))
    full[: window - 1] = m.k_max_n_per_m * np.eye(3)
    full[window - 1 :] = k
    return full, axes, frame


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--naive-samples", type=int, default=5_000)
    ap.add_argument("--rss-samples", type=int, default=10_000_000, help="0 skips the memory run")
    args = ap.parse_args()
    n = args.samples
    params = Params()
    window = params.method.window_samples()
    rng = np.random.default_rng(1)
    p = rng.normal(scale=0.1, size=(n, 3)) * np.array([2.0, 1.0, 0.5])

    k_ours = stiffness_batch(p[:20_000], window, params.method).stiffness
    k_naive = naive(p[:20_000], window, params)
    k_base = numpy_baseline(p[:20_000], window, params)[0]
    agree = (
        max(np.abs(k_ours - k_naive).max(), np.abs(k_base - k_naive).max())
        / params.method.k_max_n_per_m
    )

    t_naive = median_time(
        lambda: naive(p[: args.naive_samples], window, params), max(1, args.repeat // 2)
    )
    t_naive_per = t_naive / args.naive_samples
    t_base = median_time(lambda: numpy_baseline(p, window, params), args.repeat)
    t_kernel = median_time(lambda: stiffness_batch(p, window, params.method), args.repeat)
    t_kernel1 = median_time(
        lambda: stiffness_batch(p, window, params.method, threads=1), args.repeat
    )

    live = LiveStiffness(window, params.method)
    m_stream = min(n, 20_000)
    pushes = np.empty(m_stream)
    clock = time.perf_counter
    for i, x in enumerate(p[:m_stream]):
        t0 = clock()
        live.push(x)
        pushes[i] = clock() - t0
    t_stream_per = float(np.median(pushes))

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "bench-session.h5"
        t = np.arange(n) / params.method.rate_hz
        ee = np.zeros((n, 3))
        session = Session(
            Samples(t=t, marker=ee - p, ee=ee),
            SessionInfo(source="benchmark", rate_hz=params.method.rate_hz),
        )
        write_session(src, session, params)
        out = Path(tmp) / "bench-profile.h5"

        # Interleaved, so that both see the same state of the (shared, noisy) machine. The
        # previous output is deleted before the clock starts: freeing its blocks is not
        # the work of either (and timed, it would add the same constant to both).
        floors = ("pwrite", "h5py", "h5py-cache")
        t_e2e_runs: list[float] = []
        t_floor_runs: dict[str, list[float]] = {how: [] for how in floors}
        for _ in range(args.repeat):
            for how in floors:
                out.unlink(missing_ok=True)
                t_floor_runs[how].append(
                    median_time(lambda how=how: io_floor(src, out, n, how=how), 1)
                )
            out.unlink(missing_ok=True)
            h5format._HEAPS_CHECKED.clear()  # as in a fresh process: the input is checked
            t_e2e_runs.append(median_time(lambda: compute_profile(src, out), 1))
        t_e2e = statistics.median(t_e2e_runs)
        t_floor, t_h5py, t_cached = (statistics.median(t_floor_runs[how]) for how in floors)

    us = 1e6
    print(
        f"samples {n}, window {window}, repeat {args.repeat} (medians); max |K - naive| / K_max = {agree:.1e}"
    )
    print(f"{'':34s}{'total s':>10s}{'us/sample':>12s}{'vs naive':>10s}{'vs numpy':>10s}")
    rows = [
        ("naive loop (np.cov + eigh)", t_naive_per * n, t_naive_per),
        ("numpy baseline (cumsum + eigh)", t_base, t_base / n),
        (f"kernel ({default_threads(n)} threads)", t_kernel, t_kernel / n),
        ("kernel, 1 thread", t_kernel1, t_kernel1 / n),
        ("end to end (compute_profile)", t_e2e, t_e2e / n),
        ("I/O floor (as compute: pwrite)", t_floor, t_floor / n),
        ("  written by h5py, no chunk cache", t_h5py, t_h5py / n),
        ("  written by h5py, its chunk cache", t_cached, t_cached / n),
    ]
    for name, total, per in rows:
        print(
            f"{name:34s}{total:10.3f}{per * us:12.3f}{t_naive_per / per:10.1f}{(t_base / n) / per:10.2f}"
        )
    print(f"{'streaming (LiveStiffness.push)':34s}{'':10s}{t_stream_per * us:12.3f}")
    print(
        f"end to end = {t_e2e / t_floor:.2f} x the I/O floor "
        f"(medians of {args.repeat} interleaved runs; goal <= 2.5 x), "
        f"{t_e2e / t_h5py:.2f} x the floor written by h5py with no chunk cache, "
        f"{t_e2e / t_cached:.2f} x with its chunk cache; kernel with quaternions "
        f"{t_kernel / n * 1e9:.0f} ns/sample ({default_threads(n)} threads), "
        f"{t_kernel1 / n * 1e9:.0f} ns/sample (1 thread)"
    )
    stages(p, window, params, args.repeat)
    print(f"naive total is extrapolated from {args.naive_samples} samples")
    print(f"streaming: median of {m_stream} pushes")
    if args.rss_samples:
        rss(args.rss_samples, params)


def quaternions_by_table(frames: np.ndarray, piece: int = 1 << 15) -> np.ndarray:
    """Shepperd's method as first written (argmax pivot, gather from a stacked table), as
    a separate pass over (N, 3, 3) frames in pieces of 32k as ``quaternion_from_matrix``
    ran it: the baseline of the in-place version."""
    return np.concatenate(
        [_quaternions_by_table(frames[lo : lo + piece]) for lo in range(0, len(frames), piece)]
    )


def _quaternions_by_table(m: np.ndarray) -> np.ndarray:
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([1.0 + 2.0 * m00 - tr, 1.0 + 2.0 * m11 - tr, 1.0 + 2.0 * m22 - tr, 1.0 + tr])
    pivot = np.argmax(cand, axis=0)
    half = 0.5 / np.sqrt(np.take_along_axis(cand, pivot[None], axis=0)[0])
    s01, s02, s12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    table = np.stack(
        [
            np.stack([cand[0], s01, s02, d21]),
            np.stack([s01, cand[1], s12, d02]),
            np.stack([s02, s12, cand[2], d10]),
            np.stack([d21, d02, d10, cand[3]]),
        ]
    )
    q = np.take_along_axis(table, pivot[None, None, :], axis=0)[0] * half
    q /= np.sqrt((q * q).sum(axis=0))
    q *= np.where(q[3] < 0.0, -1.0, 1.0)
    return q.T


def stages(p: np.ndarray, window: int, params: Params, repeat: int) -> None:
    """The passes issue 17 moved or changed, each timed alone on the same rows (medians):
    what the end-to-end path paid before, and what it pays now."""
    from wiggle.compute import _ValidRanges
    from wiggle.files.provenance import file_sha256
    from wiggle.method.haptics import haptic_stiffness
    from wiggle.method.rotations import SHEPPERD_WORK_ROWS, shepperd_components

    n = len(p)
    batch = stiffness_batch(p, window, params.method)
    cols = [batch.stiffness, batch.axes, batch.rotation, batch.covariance, batch.frame]
    f = np.ascontiguousarray(batch.frame.transpose(1, 2, 0))  # component-major, as in the kernel
    piece = 1 << 15
    q_out, work = np.empty((4, piece)), np.empty((SHEPPERD_WORK_ROWS, piece))

    def quaternions_now() -> None:  # in the kernel's buffers, piece by piece
        for lo in range(0, n, piece):
            r = f[:, :, lo : lo + piece]
            shepperd_components(
                r[0, 0], r[1, 1], r[2, 2], r[0, 1], r[1, 0], r[0, 2], r[2, 0], r[1, 2], r[2, 1],
                out=q_out[:, : r.shape[2]], work=work,
            )  # fmt: skip

    def finite_before() -> None:  # np.isfinite(...).all() per column (a bool temporary each)
        for c in cols:
            bool(np.isfinite(c).all())

    def finite_now() -> None:  # a sum: one pass, no temporary
        for c in cols:
            np.isfinite(c.sum())

    chunk = CHUNK_SAMPLES

    def ranges_before() -> None:  # the valid rows gathered, then reduced
        for lo in range(0, n, chunk):
            k, g, v = (a[lo : lo + chunk] for a in (batch.stiffness, batch.gains, batch.valid))
            diag = np.diagonal(k, axis1=1, axis2=2)[v]
            diag.min(axis=0), diag.max(axis=0), g[v].min(), g[v].max(), int(v.sum())

    def ranges_now() -> None:
        r = _ValidRanges()
        for lo in range(0, n, chunk):
            r.add(*(a[lo : lo + chunk] for a in (batch.stiffness, batch.gains, batch.valid)))

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "hash-me"
        path.write_bytes(np.random.default_rng(3).bytes(180 * n))  # a session's size per sample
        t_hash = median_time(lambda: file_sha256(path), repeat)
        t_close_trunc, t_close_new = profile_file_close(Path(tmp), 305 * n, repeat)
    rows = [
        (
            "quaternions, table gather, separate pass (before)",
            median_time(lambda: quaternions_by_table(batch.frame), repeat),
            "",
        ),
        ("quaternions, in place (now)", median_time(quaternions_now, repeat), "in the kernel"),
        (
            "input SHA-256, 180 B/sample (before: in line)",
            t_hash,
            "now in a thread of its own, lowest priority",
        ),
        ("finite checks, isfinite().all() (before)", median_time(finite_before, repeat), ""),
        ("finite checks, sum (now)", median_time(finite_now, repeat), "in the append thread"),
        ("summary ranges, valid rows gathered (before)", median_time(ranges_before, repeat), ""),
        ("summary ranges, strided where= (now)", median_time(ranges_now, repeat), "append thread"),
        (
            "haptic stiffness (unchanged)",
            median_time(
                lambda: haptic_stiffness(batch.stiffness, params.method, params.haptic), repeat
            ),
            "now in the append thread",
        ),
        ("profile close, truncated temporary (before)", t_close_trunc, "ext4 flushes it"),
        ("profile close, created afresh (now)", t_close_new, ""),
    ]
    print("stages, each alone:")
    for name, total, note in rows:
        print(f"  {name:50s}{total:8.3f} s {total / n * 1e9:7.0f} ns/sample  {note}")


def profile_file_close(tmp: Path, size: int, repeat: int) -> tuple[float, float]:
    """close() of a file of ``size`` bytes just written, when it was an empty file opened
    with O_TRUNC (h5py's "w" on the reserved temporary, before) and when created anew
    (now). ext4 flushes the first on close (auto_da_alloc)."""
    block = np.ones(1 << 20, dtype=np.uint8)
    path = tmp / "close-me"

    def write_and_close(truncate: bool) -> float:
        path.unlink(missing_ok=True)
        if truncate:
            os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        for off in range(0, size, block.size):
            os.pwrite(fd, block, off)
        t0 = time.perf_counter()
        os.close(fd)
        return time.perf_counter() - t0

    closes: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(repeat):  # interleaved
        for truncate in (True, False):
            closes[truncate].append(write_and_close(truncate))
    path.unlink(missing_ok=True)
    return statistics.median(closes[True]), statistics.median(closes[False])


def io_floor(src: Path, out: Path, n: int, chunk: int = CHUNK_SAMPLES, how: str = "pwrite") -> None:
    """Read what compute reads, write what it writes, and nothing else (see the docstring).

    ``how`` the profile is written, each into a new file (not a truncated one), with the
    same datasets and dtypes, from contiguous arrays (compute's rows are contiguous slices
    of its buffers), chunk by chunk:

    - ``"pwrite"``: as ``ProfileWriter`` writes it now (the strict floor): contiguous
      datasets allocated when made, each chunk's bytes written by ``os.pwrite`` at their
      place;
    - ``"h5py"``: chunked datasets extended and written by h5py with no chunk cache, as
      ``ProfileWriter`` wrote before;
    - ``"h5py-cache"``: the same with h5py's default chunk cache (h5py's defaults throughout).
    """
    import h5py

    columns = [("t", ()), ("position", (3,)), ("stiffness", (3, 3)), ("axes", (3,))]
    columns += [("rotation", (4,)), ("valid", ()), ("haptic_stiffness", (3, 3))]
    columns += [("covariance", (3, 3))]
    # Profile-sized values, made once outside the loop (their contents are not timed).
    rows = min(n, chunk)
    blocks = {
        name: np.ones((rows, *tail), dtype=bool if name == "valid" else np.float64)
        for name, tail in columns
    }
    cache = {} if how == "h5py-cache" else {"rdcc_nbytes": 0}
    with h5py.File(src, "r") as f, h5py.File(out, "w", **cache) as g:
        if how == "pwrite":
            ds, offsets, fd = {}, {}, g.id.get_vfd_handle()
            for name, tail in columns:
                dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
                dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
                dcpl.set_fill_time(h5py.h5d.FILL_TIME_NEVER)
                ds[name] = g.create_dataset(name, (n, *tail), blocks[name].dtype, dcpl=dcpl)
                offsets[name] = ds[name].id.get_offset()
        else:
            ds = {
                name: g.create_dataset(
                    name,
                    (0, *tail),
                    dtype=blocks[name].dtype,
                    maxshape=(None, *tail),
                    chunks=(PROFILE_CHUNK_ROWS, *tail),
                )
                for name, tail in columns
            }
        for lo in range(0, n, chunk):
            hi = min(lo + chunk, n)
            for name in ("t", "marker", "ee"):
                f["samples/" + name][lo:hi]
            for name, d in ds.items():
                if how == "pwrite":
                    block = blocks[name][: hi - lo]
                    os.pwrite(fd, block, offsets[name] + lo * (block.nbytes // (hi - lo)))
                else:
                    d.resize(hi, axis=0)
                    d[lo:hi] = blocks[name][: hi - lo]


def write_big_session(path: Path, n: int, params: Params, chunk: int = 1 << 18) -> None:
    """A session of ``n`` random samples, written chunk by chunk (constant memory)."""
    from wiggle.files.session import SessionWriter

    rng = np.random.default_rng(2)
    with SessionWriter(
        path, SessionInfo(source="benchmark", rate_hz=params.method.rate_hz), params
    ) as w:
        for lo in range(0, n, chunk):
            m = min(chunk, n - lo)
            t = (lo + np.arange(m)) / params.method.rate_hz
            ee = np.zeros((m, 3))
            w.append(Samples(t=t, marker=ee - rng.normal(scale=0.1, size=(m, 3)), ee=ee))


def child_peak_rss_mb(code: str) -> tuple[float, float]:
    """Peak RSS (MB) and wall time (s) of a fresh Python running ``code``.

    The child reads its own VmHWM: ru_maxrss would not do, Linux carries it across execve,
    so a child would report this (large) benchmark process's peak.
    """
    probe = (
        "\nfor line in open('/proc/self/status'):\n"
        "    if line.startswith('VmHWM:'): print(int(line.split()[1]))"
    )
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-c", code + probe], check=True, capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    return int(res.stdout.split()[-1]) / 1024.0, wall


def rss(n: int, params: Params) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "big-session.h5"
        out = Path(tmp) / "big-profile.h5"
        write_big_session(src, n, params)
        floor, _ = child_peak_rss_mb("import wiggle.compute")
        peak, wall = child_peak_rss_mb(
            f"from wiggle.compute import compute_profile; compute_profile({str(src)!r}, {str(out)!r})"
        )
        size_mb = src.stat().st_size / 1e6
    print(
        f"memory: compute of {n} samples ({size_mb:.0f} MB session) peak RSS {peak:.0f} MB "
        f"(import alone {floor:.0f} MB), {wall:.1f} s, {wall / n * 1e6:.3f} us/sample"
    )


if __name__ == "__main__":
    main()
