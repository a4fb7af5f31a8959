"""Issue 6, long runs: statistics do not drift, counters and sums do not overflow or lose
precision, memory stays flat.

One trajectory of couette-2006 (no sensor, observe = velocity_pdf only, so no slip list grows)
is driven through the compiled kernel in chunks of equal simulated time. After every chunk the
velocity histogram and the stuck time are differenced against the previous chunk (a batch of the
run) and the resident set size (/proc/self/statm) and the Python heap (tracemalloc) are read.

* ``test_long_run_does_not_drift`` (slow, ``--runslow``; ``STICKSLIP_LONG_STEPS`` moving steps,
  default 1e9, about 6 CPU minutes at ~350 ns per step): the stuck fraction and P(v) of the first
  and the second half agree within their statistical errors, estimated from the scatter of the
  batches (batch means: each batch is thousands of stick-slip cycles long, so batches are
  independent); RSS and heap do not grow after the first chunk.
* ``test_chunked_run_memory_and_counters`` (fast): the same machinery on 3e6 steps: flat memory,
  int64 counters, the histogram partitions the moving time, and the event budget per kernel
  call does not change the trajectory.
* ``test_float_accumulation_precision``: 1e8 (slow: 1e9) additions of one step length into a
  float64 bin, as the histogram does (``acc[j] += h``, no compensated summation), keep a relative
  error below 2 N 2^-53 (the worst case of plain summation of equal terms; measured ~1e-9 at
  1e9 additions of 5.6e-3 s). The histogram bins and the clock use plain summation: at 1e9 steps
  their relative error (< ~1e-7) is far below any statistical error, so no compensation is needed.
"""

import math
import os
import tracemalloc
from fractions import Fraction

import numba as nb
import numpy as np
import pytest

import stickslip as ss
from stickslip.monte_carlo.kernels import make_kernel
from stickslip.monte_carlo.observers import VelocityHistogram
from stickslip.monte_carlo.simulation import Problem

EFFECTS = "inertia,friction,brownian,confinement,stick"
PAGE = os.sysconf("SC_PAGE_SIZE")


def _rss() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE


def _problem(V=0.01):
    scene = ss.load_scene(
        "couette-2006",
        {
            "effects": EFFECTS,
            "observe": "velocity_pdf",
            "trajectories": "1",
            "duration": "1.0",
            "V": repr(V),
        },
    )
    return scene, Problem.from_scene(scene, V)


def chunked_run(moving_steps: float, chunks: int, seed: int = 7, V: float = 0.01):
    """Drive one trajectory for about ``moving_steps`` moving steps in ``chunks`` equal pieces
    of simulated time; returns per-chunk histograms, stuck times, and memory readings."""
    scene, prob = _problem(V)
    hist = prob.observers()[0]
    kernel = make_kernel(scene, [hist])
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    state = prob.initial_state(rng)
    stats = np.zeros(4, dtype=np.int64)
    acc = hist.allocate()
    # pilot: moving steps per simulated second (also compiles and burns in)
    kernel(state, 2e3, prob.p, rng, rng, (acc,), stats, 1 << 62)
    rate = stats[0] / state[0]
    acc[:] = hist.allocate()
    stats[:] = 0
    t0 = state[0]
    piece = moving_steps / rate / chunks
    prev_bins, prev_stuck = VelocityHistogram.times(acc)[0].copy(), state[5]
    bins, stuck, rss, heap = [], [], [], []
    tracemalloc.start()
    try:
        for i in range(chunks):
            t_end = t0 + (i + 1) * piece
            while kernel(state, t_end, prob.p, rng, rng, (acc,), stats, 1 << 24) != 0:
                pass
            cur = VelocityHistogram.times(acc)[0]
            bins.append(cur - prev_bins)
            stuck.append(state[5] - prev_stuck)
            prev_bins, prev_stuck = cur.copy(), state[5]
            rss.append(_rss())
            heap.append(tracemalloc.get_traced_memory()[0])
    finally:
        tracemalloc.stop()
    return {
        "bins": np.array(bins),
        "stuck": np.array(stuck),
        "piece": piece,
        "rss": rss,
        "heap": heap,
        "stats": stats,
        "acc": acc,
        "state": state,
        "t0": t0,
        "edges": hist.edges,
    }


def _halves_agree(run, z_max=5.0):
    """First against second half: stuck fraction and P(v) bins (batch-means errors)."""
    n = len(run["stuck"]) // 2
    frac = run["stuck"] / run["piece"]
    a, b = frac[:n], frac[n : 2 * n]
    se = math.sqrt(a.var(ddof=1) / n + b.var(ddof=1) / n)
    z_stuck = abs(a.mean() - b.mean()) / se
    dens = run["bins"] / run["piece"]  # fraction of time per bin, per batch
    A, B = dens[:n], dens[n : 2 * n]
    m = A.mean(0) + B.mean(0)
    use = m > 1e-3 * m.max()  # bins with enough mass for a batch error
    seb = np.sqrt(A[:, use].var(0, ddof=1) / n + B[:, use].var(0, ddof=1) / n)
    z = np.abs(A[:, use].mean(0) - B[:, use].mean(0)) / seb
    chi2 = float(np.mean(z**2))
    return z_stuck, float(z.max()), chi2, int(use.sum()), (a.mean(), b.mean(), se)


def _memory_flat(run, rss_slack=8 << 20, heap_slack=1 << 20):
    # the first chunk may still fault in pages; after it nothing may grow
    rss, heap = run["rss"], run["heap"]
    assert max(rss[1:]) - rss[1] <= rss_slack, (
        f"RSS grew by {(max(rss[1:]) - rss[1]) / 2**20:.1f} MiB"
    )
    assert max(heap[1:]) - heap[1] <= heap_slack, (
        f"heap grew by {(max(heap[1:]) - heap[1]) / 2**20:.2f} MiB"
    )


def test_chunked_run_memory_and_counters():
    run = chunked_run(3e6, 10)
    _memory_flat(run)
    stats, acc, state = run["stats"], run["acc"], run["state"]
    assert stats.dtype == np.int64
    assert stats[0] >= 2e6 and stats[1] > 1000
    times, below, above, moving = VelocityHistogram.times(acc)
    assert math.isclose(times.sum() + below + above, moving, rel_tol=1e-9)
    T = state[0] - run["t0"]
    assert math.isclose(moving + run["stuck"].sum(), T, rel_tol=1e-9)
    # the kernel's own event budget (max_events) never cuts a step: a run driven with a tiny
    # budget per call reaches the same state as one call
    scene, prob = _problem()
    hist = prob.observers()[0]
    kernel = make_kernel(scene, [hist])
    ends = []
    for budget in (1 << 62, 1000):
        rng = np.random.default_rng(3)
        st = prob.initial_state(rng)
        sts = np.zeros(4, dtype=np.int64)
        a = hist.allocate()
        while kernel(st, 500.0, prob.p, rng, rng, (a,), sts, budget) != 0:
            pass
        ends.append((st.copy(), sts.copy(), a.copy()))
    for x, y in zip(ends[0], ends[1]):
        np.testing.assert_array_equal(x, y)


@pytest.mark.slow
def test_long_run_does_not_drift():
    steps = float(os.environ.get("STICKSLIP_LONG_STEPS", "1e9"))
    run = chunked_run(steps, 40)
    assert run["stats"][0] >= 0.9 * steps
    _memory_flat(run)
    z_stuck, z_bins, chi2, nbins, (s1, s2, se) = _halves_agree(run)
    print(
        f"\nlong run: {run['stats'][0]:.3g} moving steps, {run['stats'][1]} sticks, "
        f"T = {run['state'][0] - run['t0']:.4g} s; stuck fraction halves {s1:.6f} / {s2:.6f} "
        f"(se {se:.2g}, z {z_stuck:.2f}); P(v): {nbins} bins, max |z| {z_bins:.2f}, "
        f"mean z^2 {chi2:.2f}; RSS {run['rss'][0] / 2**20:.1f} -> {run['rss'][-1] / 2**20:.1f} "
        f"MiB, heap {run['heap'][0]} -> {run['heap'][-1]} B"
    )
    assert z_stuck < 4.0
    assert z_bins < z_max_for(nbins)
    assert chi2 < 2.0


def z_max_for(nbins):
    """|z| bound with a family-wise false alarm ~1e-4 over nbins (t-like tails of 20 batches)."""
    return 4.5 + 0.5 * math.log10(max(nbins, 1))


@nb.njit
def _sum_constant(h, n):
    s = 0.0
    for _ in range(n):
        s += h
    return s


@pytest.mark.parametrize(
    "n", [pytest.param(10**8, id="1e8"), pytest.param(10**9, id="1e9", marks=pytest.mark.slow)]
)
def test_float_accumulation_precision(n):
    for h in (5.555555555555556e-03, 1.5e-07, 1e-3):
        s = _sum_constant(h, n)
        exact = Fraction(h) * n
        rel = abs(Fraction(s) - exact) / exact
        assert float(rel) <= 2 * n * 2.0**-53, (h, n, float(rel))
