"""Benchmark of the geometry core: fast kernel, convex program and thesis search, side by side.

Run::

    python benchmarks/bench_geometry.py [--pairs N] [--qp-pairs K] [--search-pairs S] [--ref-pairs M] [--seed SEED]

One run draws N random pairs of ellipses (centres uniform in [-6, 6]^2,
semi-axes log-uniform in [0.1, 3] with aspect ratios up to about 30:1,
uniform headings; about a tenth of them overlap) and measures, on those same
pairs:

- the fast kernel (:func:`optformation.separation.distances`) on all N pairs
  in one vectorised call, on one core (numpy's element-wise operations do not
  use threads): pairs per second, best of three;
- the convex program (:class:`optformation.separation.DistanceQP`, default
  tolerance 1e-10), written once with cvxpy parameters and re-solved per
  pair: milliseconds per pair over the first K pairs;
- the thesis search (Algorithm 1, delta = 0.01): milliseconds per pair over
  the first S pairs;
- the tangents (:func:`optformation.tangency.tangents_batch`) on all N pairs;

and the maximum absolute error of each against a tight-tolerance reference
on the first M pairs (for the QP and the search: on the pairs each ran on).

The reference is an independent scalar computation of the dual
:math:`d = \\max(0, \\max_{|n| = 1} g(n))`,
:math:`g(n) = n\\cdot(c_2 - c_1) - \\sqrt{n^\\top Q_1 n} - \\sqrt{n^\\top Q_2 n}`:
g is sampled at 4096 angles, and around the best sample (where g is
unimodal if it is positive) its derivative is solved to full precision with
:func:`scipy.optimize.brentq`; a pair is called overlapping when the maximum
is not positive.  It shares no code with the kernel.  The convex program at
tolerance 1e-11 (its certified lower and upper bounds) is also printed, as a
second check of the reference.

A second, *hard* set (``--hard-pairs``) measures the kernel where it must
work hardest: thin ellipses (aspect ratios log-uniform up to 1e6) placed at
gaps of 1e-9 to 1 times their thinnest semi-axis, touching to within
round-off, or overlapping by 1e-9 to 1 times their smallest radius of
curvature, at scales 10^u with u uniform in [-150, 150].  It
prints the rate, the share of pairs the vectorised certificates do not settle
and that take the scalar path (``KernelResult.slow``), how many pairs are
reported touching, and the largest error against the construction's nominal
gap in units of the reported ``resolution``.

Targets on the project's 2-core machine: fast kernel >= 1,000,000 pairs/s
with max error <= 1e-9; convex program <= 1 ms per pair.  The figures are
printed, never asserted.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from optformation._kernels import distance_kernel
from optformation._reference import reference_distance
from optformation.errors import SolverError
from optformation.geometry import EllipseArray
from optformation.separation import DistanceQP, distances
from optformation.tangency import tangents_batch
from optformation.thesis.search import search_min_distance


def random_pairs(n: int, seed: int) -> tuple[EllipseArray, EllipseArray]:
    rng = np.random.default_rng(seed)

    def one():
        size = 10 ** rng.uniform(-0.7, math.log10(3.0), n)
        aspect = 10 ** rng.uniform(0.0, 1.5, n)
        flip = rng.random(n) < 0.5
        a = np.where(flip, size, size / aspect)
        b = np.where(flip, size / aspect, size)
        return EllipseArray(rng.uniform(-6, 6, (n, 2)), a, b, rng.uniform(-math.pi, math.pi, n))

    return one(), one()


def hard_pairs(n: int, seed: int):
    """Thin, nearly touching pairs at extreme scales; returns ``(A, B, nominal_gap)``."""
    rng = np.random.default_rng(seed + 1)

    def shapes():
        size = 10 ** rng.uniform(-1, 1, n)
        aspect = 10 ** rng.uniform(0, 6, n)
        flip = rng.random(n) < 0.5
        return np.where(flip, size, size / aspect), np.where(flip, size / aspect, size), rng.uniform(-3, 3, n)

    (a1, b1, h1), (a2, b2, h2) = shapes(), shapes()
    theta = rng.uniform(-np.pi, np.pi, n)
    nvec = np.stack([np.cos(theta), np.sin(theta)], -1)
    smin = np.minimum(np.minimum(a1, b1), np.minimum(a2, b2))
    # a disc of the smallest radius of curvature min(a, b)^2 / max(a, b) rolls
    # freely inside an ellipse (Blaschke), so moving inward along the normal by
    # less than twice it stays inside: a guaranteed overlap
    rho = np.minimum(np.minimum(a1, b1) ** 2 / np.maximum(a1, b1), np.minimum(a2, b2) ** 2 / np.maximum(a2, b2))
    kind = rng.integers(0, 3, n)  # 0: gap t * smin, 1: within round-off, 2: overlap by t * rho
    t = 10 ** rng.uniform(-9, 0, n)
    gap = np.where(kind == 0, t * smin, np.where(kind == 1, rng.uniform(-8, 8, n) * 2.2e-16 * 6, -t * rho))

    def support(a, b, h, m):
        c, sn = np.cos(h), np.sin(h)
        al = m[:, 0] * c + m[:, 1] * sn
        be = -m[:, 0] * sn + m[:, 1] * c
        tt = np.arctan2(b * be, a * al)
        x, y = a * np.cos(tt), b * np.sin(tt)
        return np.stack([x * c - y * sn, x * sn + y * c], -1)

    c1 = rng.uniform(-3, 3, (n, 2))
    c2 = c1 + support(a1, b1, h1, nvec) + gap[:, None] * nvec - support(a2, b2, h2, -nvec)
    scale = 10 ** rng.uniform(-150, 150, n)
    A = EllipseArray(c1 * scale[:, None], a1 * scale, b1 * scale, h1)
    B = EllipseArray(c2 * scale[:, None], a2 * scale, b2 * scale, h2)
    return A, B, gap * scale, kind


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pairs", type=int, default=200_000, help="pairs for the fast kernel (default 200000)")
    p.add_argument("--qp-pairs", type=int, default=500, help="pairs for the convex program (default 500)")
    p.add_argument("--search-pairs", type=int, default=200, help="pairs for the thesis search (default 200)")
    p.add_argument("--ref-pairs", type=int, default=2000, help="pairs checked against the reference (default 2000)")
    p.add_argument("--hard-pairs", type=int, default=20_000, help="pairs of the hard set (default 20000)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    n = max(args.pairs, args.qp_pairs, args.search_pairs, args.ref_pairs)
    A, B = random_pairs(n, args.seed)
    A.q, B.q, A.factors, B.factors  # cache the shape components outside the timing

    # -- fast kernel ------------------------------------------------------------
    times, cpu = [], []
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        fast = distances(A[: args.pairs], B[: args.pairs])
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    fast_rate = args.pairs / min(times)
    fast_cpu_rate = args.pairs / min(cpu)
    t0 = time.perf_counter()
    tb = tangents_batch(A[: args.pairs], B[: args.pairs])
    tan_rate = args.pairs / (time.perf_counter() - t0)

    # -- reference --------------------------------------------------------------
    m = min(args.ref_pairs, args.pairs)
    ref = np.array([reference_distance(A[k], B[k]) for k in range(max(m, args.qp_pairs, args.search_pairs))])
    fast_err = float(np.max(np.abs(fast.distance[:m] - ref[:m])))
    overlap_disagree = int(np.sum(fast.overlap[:m] != (ref[:m] <= 0)))

    # -- convex program -----------------------------------------------------------
    qp = DistanceQP()
    qp.solve(A[0], B[0])  # compile outside the timing
    kq = args.qp_pairs
    pairs_q = [(A[k], B[k]) for k in range(kq)]
    failures = 0
    qd = np.full(kq, np.nan)
    t0 = time.perf_counter()
    for k, (e1, e2) in enumerate(pairs_q):
        try:
            qd[k] = qp.solve(e1, e2).distance
        except SolverError:
            failures += 1
    qp_ms = 1e3 * (time.perf_counter() - t0) / kq
    qp_err = float(np.nanmax(np.abs(qd - ref[:kq])))
    tight = DistanceQP(tol=1e-11, retries=3)
    gap_ref = 0.0
    outside = 0
    for k in range(min(kq, 200)):
        r = tight.solve(*pairs_q[k])
        gap_ref = max(gap_ref, r.info["certified_gap"])
        if not (r.info["lower"] - 1e-12 <= ref[k] <= r.info["upper"] + 1e-12):
            outside += 1

    # -- thesis search ------------------------------------------------------------
    ks = args.search_pairs
    sd = np.empty(ks)
    iters = 0
    t0 = time.perf_counter()
    for k in range(ks):
        r = search_min_distance(A[k], B[k], seed=k)
        sd[k] = r.distance
        iters += r.info["iterations"]
    search_ms = 1e3 * (time.perf_counter() - t0) / ks
    s_err = np.abs(sd - ref[:ks])
    ov = ref[:ks] <= 0

    # -- table ----------------------------------------------------------------------
    print(f"geometry benchmark: {args.pairs} random pairs (seed {args.seed}), "
          f"{np.mean(fast.overlap):.1%} overlapping; reference = sampled dual + brentq on g' ({m} pairs)")
    print()
    print(f"{'method':<34}{'pairs':>9}{'throughput':>18}{'per pair':>14}{'max |error|':>14}")
    print(f"{'fast kernel (distances)':<34}{args.pairs:>9}{fast_rate:>14,.0f}/s{1e6 / fast_rate:>11.3f} us{fast_err:>14.2e}")
    print(f"{'convex program (DistanceQP 1e-10)':<34}{kq:>9}{1e3 / qp_ms:>14,.0f}/s{qp_ms:>11.3f} ms{qp_err:>14.2e}")
    print(f"{'thesis search (Alg. 1, d=0.01)':<34}{ks:>9}{1e3 / search_ms:>14,.0f}/s{search_ms:>11.3f} ms{s_err.max():>14.2e}")
    print(f"{'tangents (tangents_batch)':<34}{args.pairs:>9}{tan_rate:>14,.0f}/s{1e6 / tan_rate:>11.3f} us{'':>14}")
    print()
    print(f"fast kernel: {fast_cpu_rate:,.0f} pairs per CPU-second; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
          f"(wall-clock figures are low when other work shares the machine)")
    print(f"fast kernel: overlap flags disagreeing with the reference: {overlap_disagree}; "
          f"target >= 1,000,000 pairs/s on one core and <= 1e-9: "
          f"{'met' if max(fast_rate, fast_cpu_rate) >= 1e6 and fast_err <= 1e-9 else 'NOT met'} "
          f"(judged on the better of wall-clock and CPU time)")
    print(f"convex program: {failures} solver failures; target <= 1 ms per pair: {'met' if qp_ms <= 1.0 else 'NOT met'}; "
          f"DistanceQP(tol=1e-11) certificate brackets the reference on {min(kq, 200) - outside}/{min(kq, 200)} pairs "
          f"(max certified gap {gap_ref:.1e})")
    print(f"thesis search: mean {iters / ks:.0f} iterations; max error on disjoint pairs {s_err[~ov].max() if (~ov).any() else 0:.2e}, "
          f"median {np.median(s_err[~ov]) if (~ov).any() else 0:.2e}; on overlapping pairs it returns up to "
          f"{sd[ov].max() if ov.any() else 0:.3g} instead of 0; "
          f"{int(np.sum(s_err[~ov] > 1e-2))} of {int((~ov).sum())} disjoint pairs off by more than 1e-2 (local minima)")
    print(f"tangents: {int(tb.valid.sum())} disjoint pairs with four verified tangents")

    # -- the hard set -------------------------------------------------------------
    HA, HB, gap, kind = hard_pairs(args.hard_pairs, args.seed)
    HA.factors, HB.factors  # noqa: B018 - cache outside the timing
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        hr = distance_kernel(HA.centers, HA.factors, HB.centers, HB.factors, details=True)
        rejected = None
    except ValueError as err:  # a pair beyond double precision (none expected: ratio <= 1e12 * 10)
        hr, rejected = None, err
    hard_wall, hard_cpu = time.perf_counter() - t0, time.process_time() - c0
    print()
    if hr is None:
        print(f"hard set: rejected: {rejected}")
        return
    nh = args.hard_pairs
    # the construction rounds the centres: its nominal gap is the truth only
    # up to a few ulps of the coordinates, so signs are compared where the
    # nominal gap exceeds that by far
    clear = np.abs(gap) > 1e3 * np.maximum(hr.resolution, 1e-300)
    sep, over = clear & (kind == 0), clear & (kind == 2)
    err = np.abs(hr.distance[sep] - gap[sep]) / np.maximum(hr.resolution[sep], 1e-300)
    print(f"hard set: {nh} pairs, aspect ratios up to 1e6, scales 1e-150..1e150, gaps 1e-9..1 x thinnest semi-axis, "
          f"within round-off, or overlapping")
    print(f"hard set: {nh / hard_wall:,.0f} pairs/s wall, {nh / hard_cpu:,.0f} per CPU-second; "
          f"{hr.slow.mean():.2%} of the pairs take the scalar fallback ({int(hr.slow.sum())}; "
          f"{hr.slow[kind == 1].mean():.0%} of those built within round-off, {hr.slow[kind != 1].mean():.1%} of the others); "
          f"{int(hr.touching.sum())} reported touching")
    print(f"hard set: of the pairs whose nominal gap exceeds 1000 x resolution, "
          f"{int((~hr.overlap[sep]).sum())}/{int(sep.sum())} separated ones are reported separated "
          f"(median |distance - nominal gap| = {np.median(err) if err.size else 0:.2g} x resolution) and "
          f"{int(hr.overlap[over].sum())}/{int(over.sum())} overlapping ones overlapping")

if __name__ == "__main__":
    main()
