"""Benchmark of the geometry core: fast kernel, convex program and thesis search, side by side.

Run::

    python benchmarks/bench_geometry.py [--pairs N] [--qp-pairs K] [--search-pairs S] [--ref-pairs M] [--seed SEED]
    python benchmarks/bench_geometry.py --small [--seed SEED]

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

``--small`` measures instead the per-call cost of the kernel on the batch
sizes the simulations use (1 to 400 pairs per call, and up to 16384 to show
where the vectorised path takes over), on *ordinary* pairs (aspect ratios up
to 30, gaps of 1e-3 to 10 times the larger size, a fifth overlapping), side
by side with the kernel of commit 40f77f6 (uncertified, on shape entries
``q``; a verbatim copy is kept in this script, not in the package) in the
same run: microseconds per pair (CPU time, best of several rounds, each
round alternating the kernels) and their ratio.  It also prints the
compiled scalar path against the vectorised path at the larger sizes (the
cut-over :data:`optformation._kernels.COMPILED_BELOW`), and the interpreted
fallback (numba blocked, in a subprocess) that runs when numba is absent.

Targets on the project's 2-core machine: fast kernel >= 1,000,000 pairs/s
with max error <= 1e-9; convex program <= 1 ms per pair; batches of 1-48
pairs at or below the old kernel's cost per pair, 100-400 pairs at most 1.2
times it.  The figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

from optformation import _kernels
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
    p.add_argument("--small", action="store_true",
                   help="only the small-batch section: per-call cost against the old kernel (see above)")
    args = p.parse_args(argv)
    if args.small:
        small_section(args.seed)
        return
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


# -- the small-batch section (--small) --------------------------------------------

SMALL_SIZES = (1, 2, 8, 32, 48, 100, 400)
CROSS_SIZES = (400, 1000, 4000, 8192, 16384, 65536)


def ordinary_pairs(n: int, seed: int):
    """Ordinary pairs: semi-axes log-uniform in [0.1, 3] with aspect ratios up to 30, placed at gaps
    of 1e-3 to 10 times the larger size along a random direction, a fifth overlapping (by 1% to 190%
    of the smallest radius of curvature: a guaranteed overlap, see :func:`hard_pairs`)."""
    rng = np.random.default_rng(seed + 2)

    def shapes():
        size = 10 ** rng.uniform(-1, math.log10(3.0), n)
        aspect = 10 ** rng.uniform(0, math.log10(30.0), n)
        flip = rng.random(n) < 0.5
        return np.where(flip, size, size / aspect), np.where(flip, size / aspect, size), rng.uniform(-np.pi, np.pi, n)

    (a1, b1, h1), (a2, b2, h2) = shapes(), shapes()
    theta = rng.uniform(-np.pi, np.pi, n)
    nvec = np.stack([np.cos(theta), np.sin(theta)], -1)
    size = np.maximum(np.maximum(a1, b1), np.maximum(a2, b2))
    rho = np.minimum(np.minimum(a1, b1) ** 2 / np.maximum(a1, b1), np.minimum(a2, b2) ** 2 / np.maximum(a2, b2))
    over = rng.random(n) < 0.2
    gap = np.where(over, -rng.uniform(0.01, 1.9, n) * rho, 10 ** rng.uniform(-3, 1, n) * size)

    def support(a, b, h, m):
        c, sn = np.cos(h), np.sin(h)
        al = m[:, 0] * c + m[:, 1] * sn
        be = -m[:, 0] * sn + m[:, 1] * c
        tt = np.arctan2(b * be, a * al)
        x, y = a * np.cos(tt), b * np.sin(tt)
        return np.stack([x * c - y * sn, x * sn + y * c], -1)

    c1 = rng.uniform(-6, 6, (n, 2))
    c2 = c1 + support(a1, b1, h1, nvec) + gap[:, None] * nvec - support(a2, b2, h2, -nvec)
    return EllipseArray(c1, a1, b1, h1), EllipseArray(c2, a2, b2, h2)


def _batches(A, B, m: int, pool: int):
    """Consecutive batches of ``m`` pairs covering ``pool`` pairs (at least one batch), in both input forms."""
    nb = max(1, pool // m)
    fa, fb, qa, qb = A.factors, B.factors, A.q, B.q
    new, old = [], []
    for k in range(nb):
        s = slice(k * m, (k + 1) * m)
        new.append((A.centers[s], tuple(x[s] for x in fa), B.centers[s], tuple(x[s] for x in fb)))
        old.append((A.centers[s], tuple(x[s] for x in qa), B.centers[s], tuple(x[s] for x in qb)))
    return new, old


def _per_pair(calls, m: int, rounds: int):
    """CPU microseconds per pair of each ``calls[name]()`` (one pass over its batches), best of
    ``rounds`` rounds that alternate the contenders."""
    best = {name: math.inf for name in calls}
    for _ in range(rounds):
        for name, call in calls.items():
            t0 = time.process_time()
            npairs = call()
            best[name] = min(best[name], (time.process_time() - t0) / npairs)
    return {name: 1e6 * t for name, t in best.items()}


def _run_batches(kernel, batches, m):
    def call():
        for b in batches:
            kernel(*b)
        return len(batches) * m
    return call


def _interpreted_figures(seed: int, pool: int, rounds: int):
    """The interpreted fallback (numba blocked) in a subprocess: microseconds per pair per size."""
    code = ("import sys, json; sys.modules['numba'] = None; sys.path.insert(0, %r); import bench_geometry as b; "
            "print(json.dumps(b._interpreted_worker(%d, %d, %d)))" % (os.path.dirname(os.path.abspath(__file__)),
                                                                     seed, pool, rounds))
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=900)
        return {int(k): v for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items()}
    except (subprocess.SubprocessError, ValueError, IndexError) as err:
        print(f"(interpreted fallback not measured: {err})")
        return {}


def _interpreted_worker(seed: int, pool: int, rounds: int):
    assert not _kernels.HAVE_NUMBA
    A, B = ordinary_pairs(pool, seed)
    out = {}
    for m in SMALL_SIZES:
        new, _ = _batches(A, B, m, pool)
        out[m] = _per_pair({"interpreted": _run_batches(distance_kernel, new, m)}, m, rounds)["interpreted"]
    return out


def small_section(seed: int, pool: int = 4000, rounds: int = 5) -> None:
    """Per-call cost on small and medium batches: the old kernel against the current one (module docstring)."""
    A, B = ordinary_pairs(max(pool, max(CROSS_SIZES)), seed)
    A.q, B.q, A.factors, B.factors  # noqa: B018 - cache the shape components outside the timing
    # load (or compile) the compiled kernel outside the timings
    distance_kernel(A.centers[:2], tuple(x[:2] for x in A.factors), B.centers[:2], tuple(x[:2] for x in B.factors))
    fallback = _interpreted_figures(seed, pool, max(2, rounds // 2))
    print(f"small batches: ordinary pairs (aspect <= 30, gaps 1e-3..10 x size, 20% overlapping), pool of {pool}, "
          f"seed {seed}; CPU microseconds per pair, best of {rounds} alternating rounds; "
          f"numba {'present' if _kernels.HAVE_NUMBA else 'ABSENT'}")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print()
    print(f"{'pairs/call':>10}{'old (40f77f6)':>16}{'current':>12}{'current/old':>13}{'interpreted':>14}{'target':>10}")
    met = True
    for m in SMALL_SIZES:
        new, old = _batches(A, B, m, pool)
        t = _per_pair({"old": _run_batches(_distance_kernel, old, m), "new": _run_batches(distance_kernel, new, m)},
                      m, rounds)
        limit = 1.0 if m <= 48 else 1.2
        ok = t["new"] <= limit * t["old"]
        met &= ok
        interp = f"{fallback[m]:>11.2f} us" if m in fallback else f"{'-':>14}"
        print(f"{m:>10}{t['old']:>13.2f} us{t['new']:>9.2f} us{t['new'] / t['old']:>12.2f}x{interp}"
              f"{('<= %.1fx ' % limit) + ('met' if ok else 'NOT'):>12}")
    print(f"small batches: targets (1-48 pairs <= 1.0x old, 100-400 <= 1.2x old): {'met' if met else 'NOT met'}")

    # agreement of the two kernels on the pool (the old one is uncertified)
    n = pool
    new_r = distance_kernel(A.centers[:n], tuple(x[:n] for x in A.factors), B.centers[:n],
                            tuple(x[:n] for x in B.factors), details=True)
    old_r = _distance_kernel(A.centers[:n], tuple(x[:n] for x in A.q), B.centers[:n], tuple(x[:n] for x in B.q))
    print(f"small batches: {n} pairs, overlap flags differing between old and current: "
          f"{int(np.sum(old_r[3] != new_r.overlap))}; max |distance difference| "
          f"{float(np.max(np.abs(old_r[0] - new_r.distance))):.2e}; current max resolution "
          f"{float(new_r.resolution.max()):.2e}")

    # where the vectorised path takes over: on the ordinary pairs, and on the
    # random pairs of the main benchmark (mostly far apart: the vectorised
    # path's best case)
    if _kernels.HAVE_NUMBA:
        RA, RB = random_pairs(max(CROSS_SIZES), seed)
        print()
        print(f"compiled scalar path against the vectorised one, microseconds per pair "
              f"(COMPILED_BELOW = {_kernels.COMPILED_BELOW})")
        print(f"{'pairs/call':>10}{'ordinary: compiled':>21}{'vectorised':>13}{'random: compiled':>19}{'vectorised':>13}")
        keep = _kernels.COMPILED_BELOW
        try:
            for m in CROSS_SIZES:
                row = []
                for X, Y in ((A, B), (RA, RB)):
                    new, _ = _batches(X, Y, m, max(m, pool))

                    def path(limit, batches=new, m=m):
                        def call():
                            _kernels.COMPILED_BELOW = limit
                            for b in batches:
                                distance_kernel(*b)
                            return len(batches) * m
                        return call

                    t = _per_pair({"compiled": path(10**18), "vector": path(0)}, m, rounds)
                    row += [t["compiled"], t["vector"]]
                print(f"{m:>10}{row[0]:>18.3f} us{row[1]:>10.3f} us{row[2]:>16.3f} us{row[3]:>10.3f} us")
        finally:
            _kernels.COMPILED_BELOW = keep


# ---------------------------------------------------------------------------
# The kernel of commit 40f77f6 (optformation/separation.py, lines 184-631),
# verbatim: the "old kernel" of --small (uncertified, on shape entries q).
# ---------------------------------------------------------------------------

_CHUNK = 16384

def _pw_coefficients(rx, ry, a11, a12, a22, b11, b12, b22):
    r"""Polynomial coefficients of the Perram-Wertheim function in 2-D.

    With :math:`M(\lambda) = Q_1 + \lambda (Q_2 - Q_1)`,
    :math:`\det M = A_0 + A_1\lambda + A_2\lambda^2` and
    :math:`r^\top \mathrm{adj}(M)\, r = B_0 + B_1\lambda`, so that
    :math:`f(\lambda) = \lambda(1-\lambda)(B_0 + B_1\lambda)/\det M(\lambda)`.
    """
    d11 = b11 - a11
    d12 = b12 - a12
    d22 = b22 - a22
    A0 = a11 * a22 - a12 * a12
    A1 = a11 * d22 + d11 * a22 - 2.0 * a12 * d12
    A2 = d11 * d22 - d12 * d12
    rxx = rx * rx
    rxy = rx * ry
    ryy = ry * ry
    B0 = a22 * rxx - 2.0 * a12 * rxy + a11 * ryy
    B1 = d22 * rxx - 2.0 * d12 * rxy + d11 * ryy
    # start: exact for circles, s1 / (s1 + s2) with s_i the support radius along r
    s1 = np.sqrt(a11 * rxx + 2.0 * a12 * rxy + a22 * ryy)
    s2 = np.sqrt(b11 * rxx + 2.0 * b12 * rxy + b22 * ryy)
    tot = s1 + s2
    lam0 = np.where(tot > 0, s1 / np.where(tot > 0, tot, 1.0), 0.5)
    return (A0, A1, A2, B0, B1), (d11, d12, d22), lam0


def _pw_newton(coef, lam, lo, hi, iters: int):
    r"""Safeguarded Newton on :math:`f'(\lambda)` inside the bracket ``[lo, hi]``.

    :math:`f` is concave on [0, 1] with :math:`f'(0) > 0 > f'(1)` for
    :math:`r \ne 0`; a Newton step that leaves the bracket (or meets a
    non-negative curvature) is replaced by bisection.
    """
    A0, A1, A2, B0, B1 = coef
    prev = lam
    done = np.zeros(lam.shape, dtype=bool)
    for _ in range(iters):
        N = lam * (1.0 - lam) * (B0 + B1 * lam)
        N1 = B0 + 2.0 * (B1 - B0) * lam - 3.0 * B1 * lam * lam
        N2 = 2.0 * (B1 - B0) - 6.0 * B1 * lam
        D = A0 + (A1 + A2 * lam) * lam
        D1 = A1 + 2.0 * A2 * lam
        num1 = N1 * D - N * D1
        f2 = (N2 * D - 2.0 * A2 * N) * D - 2.0 * D1 * num1  # f'' * D^3
        pos = num1 > 0
        lo = np.where(pos, lam, lo)
        hi = np.where(pos, hi, lam)
        step = lam - num1 * D / np.where(f2 < 0, f2, -1.0)
        ok = (f2 < 0) & (step >= lo) & (step <= hi)
        lam = np.where(ok, step, 0.5 * (lo + hi))
        done = np.abs(lam - prev) <= 1e-15
        if np.all(done):
            break
        prev = lam
    return lam, lo, hi, done


def _pw_point(rx, ry, a11, a12, a22, dq, lam, coef):
    """Contact value, normal ``w = M^{-1} r`` and scale factors at ``lam``."""
    A0, A1, A2, B0, B1 = coef
    d11, d12, d22 = dq
    D = A0 + (A1 + A2 * lam) * lam
    F = lam * (1.0 - lam) * (B0 + B1 * lam) / D
    m11 = a11 + lam * d11
    m12 = a12 + lam * d12
    m22 = a22 + lam * d22
    wx = (m22 * rx - m12 * ry) / D
    wy = (-m12 * rx + m11 * ry) / D
    return F, wx, wy


def _pw_kernel(rx, ry, a11, a12, a22, b11, b12, b22, iters: int = 60):
    r"""Maximise the Perram-Wertheim function; returns ``(lam, F, wx, wy)``.

    ``w = M(\lambda^*)^{-1} r`` is normal to both scaled ellipses at the
    contact point :math:`c_1 + (1-\lambda^*) Q_1 w`.
    """
    coef, dq, lam = _pw_coefficients(rx, ry, a11, a12, a22, b11, b12, b22)
    lam, _, _, _ = _pw_newton(coef, lam, np.zeros_like(lam), np.ones_like(lam), iters)
    F, wx, wy = _pw_point(rx, ry, a11, a12, a22, dq, lam, coef)
    return lam, F, wx, wy


def _dual_terms(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, ta, tb):
    r"""Value and first two angular derivatives of the dual function.

    For :math:`n = (\cos\theta, \sin\theta)`, :math:`t = n'`,
    :math:`q = n^\top Q n`, :math:`p = t^\top Q n`, :math:`h = \sqrt q`:
    :math:`h' = p/h`, :math:`h'' = (t^\top Q t - q)/h - p^2/h^3` with
    :math:`t^\top Q t = \mathrm{tr}\,Q - q`, and
    :math:`g = n\cdot r - h_1 - h_2`, :math:`g' = t\cdot r - h_1' - h_2'`,
    :math:`g'' = -n\cdot r - h_1'' - h_2''`.
    """
    ax = a11 * nx + a12 * ny
    ay = a12 * nx + a22 * ny
    qa = nx * ax + ny * ay
    ha = np.sqrt(qa)
    pa = nx * ay - ny * ax
    bx = b11 * nx + b12 * ny
    by = b12 * nx + b22 * ny
    qb = nx * bx + ny * by
    hb = np.sqrt(qb)
    pb = nx * by - ny * bx
    nr = nx * rx + ny * ry
    pa_h = pa / ha
    pb_h = pb / hb
    g = nr - ha - hb
    g1 = (nx * ry - ny * rx) - pa_h - pb_h
    g2 = (pa_h * pa_h - ta + 2.0 * qa) / ha + (pb_h * pb_h - tb + 2.0 * qb) / hb - nr
    return g, g1, g2


def _dual_ascent(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, max_iter: int = 80, handoff: int = 0):
    r"""Safeguarded Newton ascent of the dual :math:`g` from unit directions.

    The direction is updated as ``n <- normalise(n + s t)``, which matches a
    rotation by ``s`` to second order, so the Newton step
    :math:`s = -g'/g''` keeps quadratic convergence.  A candidate that does
    not increase :math:`g` is rejected and the step halved (the line search
    is folded into the iteration, so every iteration costs one evaluation).
    Entries that have converged are compacted away; once no more than
    ``handoff`` entries remain active, the iteration stops and flags them
    (numpy's per-call overhead would dominate their last iterations; the
    caller finishes them with the scalar kernel).

    Returns the final unit directions, the dual values there and the
    boolean mask of entries handed off unfinished.
    """
    nx = np.array(nx, dtype=float)
    ny = np.array(ny, dtype=float)
    ta = a11 + a22
    tb = b11 + b22
    scale = np.abs(rx) + np.abs(ry) + np.sqrt(ta) + np.sqrt(tb)
    g, g1, g2 = _dual_terms(nx, ny, rx, ry, a11, a12, a22, b11, b12, b22, ta, tb)
    out_x, out_y, out_g = nx, ny, g.copy()
    idx = np.arange(nx.shape[0])
    shrink = np.ones_like(nx)
    pending = np.zeros(nx.shape[0], dtype=bool)
    # current working arrays (compacted as entries converge)
    w = [rx, ry, a11, a12, a22, b11, b12, b22, ta, tb, scale]
    for _ in range(max_iter):
        s = np.where(g2 < 0, -g1 / np.where(g2 < 0, g2, -1.0), np.copysign(0.25, g1))
        s = np.clip(s, -0.5, 0.5) * shrink
        # a Newton step below 1e-12 rad leaves an error of order 1e-24 in g;
        # a step halved twenty times means round-off has been reached
        active = (np.abs(s) > 1e-12) & (np.abs(g1) > 1e-15 * w[10]) & (shrink > 1e-6)
        n_act = int(np.count_nonzero(active))
        if n_act == 0:
            break
        if n_act <= handoff:
            pending[idx[active]] = True
            break
        if n_act < 0.5 * active.shape[0]:
            out_x[idx] = nx
            out_y[idx] = ny
            out_g[idx] = g
            keep = np.nonzero(active)[0]
            idx = idx[keep]
            nx, ny, g, g1, g2, s, shrink = (v[keep] for v in (nx, ny, g, g1, g2, s, shrink))
            w = [v[keep] for v in w]
            active = np.ones(keep.shape[0], dtype=bool)
        cx = nx - s * ny
        cy = ny + s * nx
        inv = 1.0 / np.sqrt(cx * cx + cy * cy)
        cx *= inv
        cy *= inv
        gc, g1c, g2c = _dual_terms(cx, cy, *w[:10])
        acc = (gc >= g - 4e-16 * w[10]) & active
        nx = np.where(acc, cx, nx)
        ny = np.where(acc, cy, ny)
        g = np.where(acc, gc, g)
        g1 = np.where(acc, g1c, g1)
        g2 = np.where(acc, g2c, g2)
        shrink = np.where(acc, 1.0, 0.5 * shrink)
    else:
        if idx.size:
            pending[idx[active]] = True
    out_x[idx] = nx
    out_y[idx] = ny
    out_g[idx] = g
    return out_x, out_y, out_g, pending


def _distance_kernel(c1, q1, c2, q2):
    """Exact minimum distance for equal-length arrays (no validation).

    Parameters are centres ``(n, 2)`` and shape components ``(q11, q12,
    q22)`` each ``(n,)``.  Returns ``distance, p1, p2, overlap, normal``.
    """
    n = c1.shape[0]
    dist = np.empty(n)
    p1 = np.empty((n, 2))
    p2 = np.empty((n, 2))
    ov = np.empty(n, dtype=bool)
    nrm = np.empty((n, 2))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for s in range(0, n, _CHUNK):
            e = min(n, s + _CHUNK)
            sl = slice(s, e)
            out = _distance_chunk(c1[sl], [q[sl] for q in q1], c2[sl], [q[sl] for q in q2])
            dist[sl], p1[sl], p2[sl], ov[sl], nrm[sl] = out
    return dist, p1, p2, ov, nrm


def _distance_chunk(c1, q1, c2, q2):
    r"""One cache-sized chunk of :func:`_distance_kernel`.

    1. A few Newton steps on the contact function give :math:`\lambda` and
       the normal :math:`w = M(\lambda)^{-1} r`.  For *any* :math:`\lambda`,
       the point :math:`x(\lambda) = c_1 + (1-\lambda) Q_1 w = c_2 - \lambda
       Q_2 w` lies on :math:`E_1` scaled by
       :math:`\mu_1 = (1-\lambda)\sqrt{w^\top Q_1 w}` and on :math:`E_2`
       scaled by :math:`\mu_2 = \lambda\sqrt{w^\top Q_2 w}`, and the line
       through it with normal :math:`w` is tangent to both and separates
       them.  So :math:`\min(\mu_1, \mu_2) > 1` certifies that :math:`w`
       strictly separates :math:`E_1` and :math:`E_2` (it lies in the arc
       where the dual is positive and unimodal), and
       :math:`\max(\mu_1, \mu_2) \le 1` certifies overlap
       (:math:`x(\lambda)` lies in both).
    2. Pairs certified neither way (nearly touching) get the contact
       function maximised to machine precision, where
       :math:`\mu_1 = \mu_2 = \sqrt F`.
    3. The dual ascent from :math:`w` gives the distance and closest points.
    """
    a11, a12, a22 = q1
    b11, b12, b22 = q2
    rx = c2[:, 0] - c1[:, 0]
    ry = c2[:, 1] - c1[:, 1]
    m = rx.shape[0]
    if m <= _SCALAR_BELOW:
        return _scalar_rows(np.arange(m), c1, q1, c2, q2, (np.zeros(m), np.empty((m, 2)), np.empty((m, 2)),
                                                          np.zeros(m, dtype=bool), np.empty((m, 2))))
    coef, dq, lam = _pw_coefficients(rx, ry, a11, a12, a22, b11, b12, b22)
    lo = np.zeros(m)
    hi = np.ones(m)
    lam, lo, hi, _ = _pw_newton(coef, lam, lo, hi, 3)
    F, wx, wy = _pw_point(rx, ry, a11, a12, a22, dq, lam, coef)
    mu1 = (1.0 - lam) ** 2 * (a11 * wx * wx + 2.0 * a12 * wx * wy + a22 * wy * wy)
    mu2 = lam * lam * (b11 * wx * wx + 2.0 * b12 * wx * wy + b22 * wy * wy)
    sep = (mu1 > 1.0) & (mu2 > 1.0)
    # both scale factors <= 1: the contact point lies in both ellipses
    overlap = (mu1 <= 1.0) & (mu2 <= 1.0)
    unsure = np.nonzero(~(sep | overlap))[0]
    scalar = np.zeros(m, dtype=bool)
    if unsure.size:
        cu = tuple(c[unsure] for c in coef)
        lu, _, _, conv = _pw_newton(cu, lam[unsure], lo[unsure], hi[unsure], 12)
        # the slow tail of the contact function is finished by the scalar kernel
        scalar[unsure[~conv]] = True
        Fu, wxu, wyu = _pw_point(
            rx[unsure], ry[unsure], a11[unsure], a12[unsure], a22[unsure],
            tuple(d[unsure] for d in dq), lu, cu,
        )
        same = (rx[unsure] == 0) & (ry[unsure] == 0)
        Fu = np.where(same, 0.0, Fu)
        lam[unsure], F[unsure], wx[unsure], wy[unsure] = lu, Fu, wxu, wyu
        # borderline contact values (F within 1e-8 of 1) still go through the
        # dual ascent, which then decides; clear overlaps stop here
        overlap[unsure] = Fu <= 1.0 - 1e-8
    overlap &= ~scalar
    dist = np.zeros(m)
    p1 = np.empty((m, 2))
    p2 = np.empty((m, 2))
    nn = np.sqrt(wx * wx + wy * wy)
    normal = np.empty((m, 2))
    normal[:, 0] = np.where(nn > 0, wx / np.where(nn > 0, nn, 1.0), 1.0)
    normal[:, 1] = np.where(nn > 0, wy / np.where(nn > 0, nn, 1.0), 0.0)

    io = np.nonzero(overlap)[0]
    if io.size:
        # the contact point c1 + (1 - lam) Q1 w lies in both ellipses
        l1 = 1.0 - lam[io]
        px = c1[io, 0] + l1 * (a11[io] * wx[io] + a12[io] * wy[io])
        py = c1[io, 1] + l1 * (a12[io] * wx[io] + a22[io] * wy[io])
        same = (rx[io] == 0) & (ry[io] == 0)
        px = np.where(same, c1[io, 0], px)
        py = np.where(same, c1[io, 1], py)
        p1[io, 0] = p2[io, 0] = px
        p1[io, 1] = p2[io, 1] = py

    idj = np.nonzero(~overlap & ~scalar)[0]
    if idj.size:
        sub1 = (a11[idj], a12[idj], a22[idj])
        sub2 = (b11[idj], b12[idj], b22[idj])
        vx, vy, g, pend = _dual_ascent(
            normal[idj, 0], normal[idj, 1], rx[idj], ry[idj], *sub1, *sub2, max_iter=40, handoff=_HANDOFF
        )
        scalar[idj[pend]] = True
        qax = sub1[0] * vx + sub1[1] * vy
        qay = sub1[1] * vx + sub1[2] * vy
        ha = np.sqrt(vx * qax + vy * qay)
        qbx = sub2[0] * vx + sub2[1] * vy
        qby = sub2[1] * vx + sub2[2] * vy
        hb = np.sqrt(vx * qbx + vy * qby)
        p1[idj, 0] = c1[idj, 0] + qax / ha
        p1[idj, 1] = c1[idj, 1] + qay / ha
        p2[idj, 0] = c2[idj, 0] - qbx / hb
        p2[idj, 1] = c2[idj, 1] - qby / hb
        normal[idj, 0] = vx
        normal[idj, 1] = vy
        touching = ~(g > 0.0)  # round-off at contact: call it contact
        dist[idj] = np.where(touching, 0.0, g)
        if np.any(touching):
            j = idj[touching]
            mid = 0.5 * (p1[j] + p2[j])
            p1[j] = mid
            p2[j] = mid
            overlap[j] = True
    out = (dist, p1, p2, overlap, normal)
    if np.any(scalar):
        _scalar_rows(np.nonzero(scalar)[0], c1, q1, c2, q2, out)
    return out


#: batches at most this long go through the scalar kernel (numpy's per-call
#: overhead dominates below it)
_SCALAR_BELOW = 32
#: the dual ascent hands its last few unfinished entries to the scalar kernel
_HANDOFF = 4


def _scalar_rows(rows, c1, q1, c2, q2, out):
    """Fill ``out = (dist, p1, p2, overlap, normal)`` at ``rows`` with :func:`_distance_scalar`."""
    dist, p1, p2, overlap, normal = out
    for k in rows.tolist():
        d, a, b, ov, nrm = _distance_scalar(
            (float(c1[k, 0]), float(c1[k, 1])), (float(q1[0][k]), float(q1[1][k]), float(q1[2][k])),
            (float(c2[k, 0]), float(c2[k, 1])), (float(q2[0][k]), float(q2[1][k]), float(q2[2][k])),
        )
        dist[k] = d
        p1[k] = a
        p2[k] = b
        overlap[k] = ov
        normal[k] = nrm
    return out


def _distance_scalar(c1, q1, c2, q2):
    """The kernel of :func:`_distance_chunk` for one pair, in Python floats.

    The same algorithm (contact-function start, safeguarded Newton ascent of
    the dual), written for scalars because numpy's per-call overhead
    dominates a single pair.  Returns ``(distance, p1, p2, overlap, normal)``.
    """
    a11, a12, a22 = q1
    b11, b12, b22 = q2
    x1, y1 = c1
    rx, ry = c2[0] - x1, c2[1] - y1
    if rx == 0.0 and ry == 0.0:
        return 0.0, (x1, y1), (x1, y1), True, (1.0, 0.0)
    d11, d12, d22 = b11 - a11, b12 - a12, b22 - a22
    A0 = a11 * a22 - a12 * a12
    A1 = a11 * d22 + d11 * a22 - 2.0 * a12 * d12
    A2 = d11 * d22 - d12 * d12
    B0 = a22 * rx * rx - 2.0 * a12 * rx * ry + a11 * ry * ry
    B1 = d22 * rx * rx - 2.0 * d12 * rx * ry + d11 * ry * ry
    s1 = math.sqrt(a11 * rx * rx + 2 * a12 * rx * ry + a22 * ry * ry)
    s2 = math.sqrt(b11 * rx * rx + 2 * b12 * rx * ry + b22 * ry * ry)
    if not s1 + s2 > 0.0:
        # centre offset so small that its square underflows: as concentric
        # (the vectorised kernel also reports these pairs as overlapping)
        return 0.0, (x1, y1), (x1, y1), True, (1.0, 0.0)
    lam = s1 / (s1 + s2)
    lo, hi = 0.0, 1.0
    for _ in range(40):
        N = lam * (1.0 - lam) * (B0 + B1 * lam)
        N1 = B0 + 2.0 * (B1 - B0) * lam - 3.0 * B1 * lam * lam
        N2 = 2.0 * (B1 - B0) - 6.0 * B1 * lam
        D = A0 + (A1 + A2 * lam) * lam
        D1 = A1 + 2.0 * A2 * lam
        num1 = N1 * D - N * D1
        f1 = num1 / (D * D)
        f2 = (N2 * D - N * 2.0 * A2) / (D * D) - 2.0 * D1 * num1 / (D * D * D)
        if f1 > 0:
            lo = lam
        else:
            hi = lam
        step = lam - f1 / f2 if f2 < 0 else -1.0
        new = step if lo <= step <= hi else 0.5 * (lo + hi)
        if abs(new - lam) <= 1e-15:
            lam = new
            break
        lam = new
    D = A0 + (A1 + A2 * lam) * lam
    F = lam * (1.0 - lam) * (B0 + B1 * lam) / D
    m11, m12, m22 = a11 + lam * d11, a12 + lam * d12, a22 + lam * d22
    nx, ny = m22 * rx - m12 * ry, -m12 * rx + m11 * ry
    if F <= 1.0 - 1e-8:
        wx, wy = nx / D, ny / D
        px = x1 + (1 - lam) * (a11 * wx + a12 * wy)
        py = y1 + (1 - lam) * (a12 * wx + a22 * wy)
        nn = math.hypot(nx, ny)
        return 0.0, (px, py), (px, py), True, (nx / nn, ny / nn)
    nn = math.hypot(nx, ny)
    nx, ny = nx / nn, ny / nn

    def value(nx, ny):
        return (nx * rx + ny * ry
                - math.sqrt(a11 * nx * nx + 2.0 * a12 * nx * ny + a22 * ny * ny)
                - math.sqrt(b11 * nx * nx + 2.0 * b12 * nx * ny + b22 * ny * ny))

    scale = abs(rx) + abs(ry) + math.sqrt(a11 + a22) + math.sqrt(b11 + b22)
    for _ in range(60):
        ax, ay = a11 * nx + a12 * ny, a12 * nx + a22 * ny
        qa = nx * ax + ny * ay
        ha = math.sqrt(qa)
        pa = nx * ay - ny * ax
        bx, by = b11 * nx + b12 * ny, b12 * nx + b22 * ny
        qb = nx * bx + ny * by
        hb = math.sqrt(qb)
        pb = nx * by - ny * bx
        nr = nx * rx + ny * ry
        g = nr - ha - hb
        g1 = nx * ry - ny * rx - pa / ha - pb / hb
        g2 = (-nr - (a11 + a22 - 2.0 * qa) / ha + pa * pa / (ha * qa)
              - (b11 + b22 - 2.0 * qb) / hb + pb * pb / (hb * qb))
        st = -g1 / g2 if g2 < 0 else math.copysign(0.25, g1)
        st = max(-0.5, min(0.5, st))
        # the convergence tests of the vectorised ascent (_dual_ascent)
        if abs(st) <= 1e-12 or abs(g1) <= 1e-15 * scale:
            break
        tx, ty = -ny, nx
        accepted = False
        for _k in range(20):
            cx, cy = nx + st * tx, ny + st * ty
            cn = math.hypot(cx, cy)
            cx, cy = cx / cn, cy / cn
            if value(cx, cy) >= g - 4e-16 * scale:
                accepted = True
                break
            st *= 0.5
            if abs(st) <= 1e-12:
                break
        if not accepted:
            break
        nx, ny = cx, cy
    ax, ay = a11 * nx + a12 * ny, a12 * nx + a22 * ny
    ha = math.sqrt(nx * ax + ny * ay)
    bx, by = b11 * nx + b12 * ny, b12 * nx + b22 * ny
    hb = math.sqrt(nx * bx + ny * by)
    g = nx * rx + ny * ry - ha - hb
    p1 = (x1 + ax / ha, y1 + ay / ha)
    p2 = (c2[0] - bx / hb, c2[1] - by / hb)
    if g <= 0.0:
        mid = (0.5 * (p1[0] + p2[0]), 0.5 * (p1[1] + p2[1]))
        return 0.0, mid, mid, True, (nx, ny)
    return g, p1, p2, False, (nx, ny)


if __name__ == "__main__":
    main()
