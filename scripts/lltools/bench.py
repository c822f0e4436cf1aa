"""scripts/bench: timings that print, never assert (README, "Benchmarks")."""
from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from . import paths  # noqa: F401
from .experiment import Scenario, run_offline


def _time_per_call(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_offline(duration: float) -> dict:
    res = {}
    for name in ("rise_ll", "rise_baseline", "pd_ll"):
        t0 = time.perf_counter()
        run_offline(name, Scenario(duration=duration))
        wall = time.perf_counter() - t0
        res[name] = wall
        print(f"offline loop  {name:14s} {duration:.0f} s simulated in {wall:6.2f} s wall: "
              f"{duration / wall:6.1f} simulated s per wall s", flush=True)
    return res


def bench_cores() -> None:
    from ll_control.core.allocation import ThrusterAllocator
    from ll_fusion.core.fusion import LateralLineFusion
    from ll_sensors.core.vehicle import load_vehicle
    v = load_vehicle()
    fusion = LateralLineFusion(v)
    rng = np.random.default_rng(0)
    p = fusion.hydrostatic + rng.normal(0, 50, 18)
    t = _time_per_call(lambda: fusion.estimate(p), 20000)
    print(f"fusion        per sample: median {statistics.median(t) * 1e6:6.1f} us, "
          f"p99 {np.percentile(t, 99) * 1e6:6.1f} us", flush=True)
    alloc = ThrusterAllocator(v.thruster_matrix(), *v.thruster_limits())
    taus = rng.normal(0, [3, 8, 1.5], (5000, 3))
    it = iter(taus)
    t = _time_per_call(lambda: alloc.solve(next(it)), len(taus))
    print(f"allocation    per call (active set, ours): median {statistics.median(t) * 1e6:6.1f} us", flush=True)
    try:
        from scipy.optimize import lsq_linear
    except ImportError:
        return
    lo, hi = v.thruster_limits()
    B = v.thruster_matrix()
    A = np.vstack([B, np.sqrt(1e-9) * np.eye(5)])
    it = iter(taus[:500])
    t = _time_per_call(lambda: lsq_linear(A, np.concatenate([next(it), np.zeros(5)]), bounds=(lo, hi)), 500)
    print(f"allocation    per call (scipy lsq_linear):  median {statistics.median(t) * 1e6:6.1f} us", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/bench", description=__doc__)
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per offline run")
    ap.add_argument("--only", choices=["offline", "cores"], help="run one group only")
    args = ap.parse_args(argv)
    print(f"bench: {time.strftime('%Y-%m-%d %H:%M')}, python {sys.version.split()[0]}, numpy {np.__version__}")
    if args.only in (None, "cores"):
        bench_cores()
    if args.only in (None, "offline"):
        bench_offline(args.duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
