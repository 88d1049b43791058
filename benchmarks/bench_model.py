"""Benchmark of the bundled model (issue 3): AQMH 4228 at 110 km/h over 18 bays with a weld dip.

Runs the default (compiled Zhai explicit) scheme and the reference (scipy RK45) in the same process and
prints wall time, steps, right-hand-side evaluations, the speed ratio and the differences of the
peak contact force and peak sleeper displacement.

Targets: default < 0.5 s on one core, >= 50x faster than the reference, peaks within 0.5 %.

Usage::

    .venv/bin/python benchmarks/bench_model.py [--repeat 5] [--ref-rtol 1e-6] [--json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed repeats of the default scheme (best is reported)")
    ap.add_argument("--ref-rtol", type=float, default=1e-6, help="reference RK45 relative tolerance")
    ap.add_argument("--ref-atol", type=float, default=1e-9, help="reference RK45 absolute tolerance [m, m/s]")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    t0 = time.perf_counter()
    from trackaccel.model.params import default_params
    from trackaccel.model.simulate import simulate

    import_s = time.perf_counter() - t0
    p = default_params("aqmh4228", speed_kmh=110.0, start_bay=1.0, end_bay=18.0).replace(defect__name="site1")

    t0 = time.perf_counter()
    simulate(p, energy=False)  # warm-up: numba compile (or cache load)
    first_call_s = time.perf_counter() - t0

    best_total, best_int, best_cpu, fast = float("inf"), float("inf"), float("inf"), None
    for _ in range(a.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        r = simulate(p, energy=False)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        best_cpu = min(best_cpu, cpu)
        if total < best_total:
            best_total, best_int, fast = total, r.integration_s, r
    simulate(p, energy=False, scheme="newmark")  # warm-up of the implicit kernel
    nm_best, nm = float("inf"), None
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        r = simulate(p, energy=False, scheme="newmark")
        if time.perf_counter() - t0 < nm_best:
            nm_best, nm = time.perf_counter() - t0, r
    t0, c0 = time.perf_counter(), time.process_time()
    ref = simulate(p, method="reference", rtol=a.ref_rtol, atol=a.ref_atol, energy=False)
    ref_total, ref_cpu = time.perf_counter() - t0, time.process_time() - c0

    out = {
        "case": "AQMH 4228, 110 km/h, kb 35 MN/m, site1 weld, trailing axle bay 1 -> 18",
        "import_s": import_s,
        "first_call_s (compile or cache load)": first_call_s,
        "default": {"wall_time_s": best_total, "integration_s": best_int, "steps": fast.steps,
                    "rhs_evals": fast.rhs_evals, "newton_iters": fast.newton_iters, "dt_s": fast.dt,
                    "peak_contact_force_kn": fast.peak_contact_force_kn,
                    "peak_sleeper_displacement_mm": fast.peak_sleeper_displacement_mm,
                    "min_contact_force_kn": fast.min_contact_force_kn},
        "reference": {"method": ref.method, "rtol": a.ref_rtol, "atol": a.ref_atol, "wall_time_s": ref_total,
                      "integration_s": ref.integration_s, "steps": ref.steps, "rhs_evals": ref.rhs_evals,
                      "peak_contact_force_kn": ref.peak_contact_force_kn,
                      "peak_sleeper_displacement_mm": ref.peak_sleeper_displacement_mm,
                      "min_contact_force_kn": ref.min_contact_force_kn},
        "speed_ratio": ref_total / best_total,
        "newmark": {"wall_time_s": nm_best, "steps": nm.steps, "newton_iters": nm.newton_iters,
                    "speed_ratio": ref_total / nm_best,
                    "peak_force_rel_diff": nm.peak_contact_force_kn / ref.peak_contact_force_kn - 1,
                    "peak_displacement_rel_diff": nm.peak_sleeper_displacement_mm / ref.peak_sleeper_displacement_mm - 1},
        "cpu_time_s": {"default": best_cpu, "reference": ref_cpu, "ratio": ref_cpu / best_cpu},
        "load_average_1min": os.getloadavg()[0],
        "peak_force_rel_diff": fast.peak_contact_force_kn / ref.peak_contact_force_kn - 1,
        "peak_displacement_rel_diff": fast.peak_sleeper_displacement_mm / ref.peak_sleeper_displacement_mm - 1,
        "simulated_time_s": float(fast.t[-1]),
    }
    out["targets"] = {
        "default_under_0.5s": best_total < 0.5,
        "ratio_at_least_50": out["speed_ratio"] >= 50,
        "peaks_within_0.5pct": abs(out["peak_force_rel_diff"]) < 0.005 and abs(out["peak_displacement_rel_diff"]) < 0.005,
    }
    if a.json:
        print(json.dumps(out, indent=2))
        return
    d, rf = out["default"], out["reference"]
    print(out["case"])
    print(f"first call (numba compile or cache load): {first_call_s:.2f} s")
    print(f"default   : {fast.method}, {d['wall_time_s']:.4f} s wall ({d['integration_s']:.4f} s integrating), {d['steps']} steps, "
          f"{d['rhs_evals']} RHS evals, {d['newton_iters']} contact Newton iterations, dt {d['dt_s']:.3g} s")
    print(f"reference : {rf['wall_time_s']:.2f} s wall, {rf['steps']} steps, {rf['rhs_evals']} RHS evals "
          f"({rf['method']}, rtol {a.ref_rtol:g})")
    print(f"ratio     : {out['speed_ratio']:.1f}x wall, {out['cpu_time_s']['ratio']:.1f}x CPU "
          f"({out['cpu_time_s']['default']:.3f} s vs {out['cpu_time_s']['reference']:.2f} s); "
          f"simulated {out['simulated_time_s']:.3f} s of travel; load average {out['load_average_1min']:.1f}")
    print(f"peak force: {d['peak_contact_force_kn']:.2f} vs {rf['peak_contact_force_kn']:.2f} kN "
          f"({100 * out['peak_force_rel_diff']:+.3f} %)")
    print(f"peak disp : {d['peak_sleeper_displacement_mm']:.4f} vs {rf['peak_sleeper_displacement_mm']:.4f} mm "
          f"({100 * out['peak_displacement_rel_diff']:+.4f} %)")
    n = out["newmark"]
    print(f"newmark   : {n['wall_time_s']:.4f} s wall, {n['steps']} steps, {n['newton_iters']} Newton iterations, "
          f"ratio {n['speed_ratio']:.1f}x, peak force {100 * n['peak_force_rel_diff']:+.3f} %, "
          f"disp {100 * n['peak_displacement_rel_diff']:+.4f} %  (scheme='newmark', not the default)")
    print("targets   :", ", ".join(f"{k}={'PASS' if v else 'FAIL'}" for k, v in out["targets"].items()))


if __name__ == "__main__":
    main()
