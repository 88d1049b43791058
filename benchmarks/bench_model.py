"""Benchmark of the bundled model (issues 3 and 12): AQMH 4228 at 110 km/h over 18 bays with a weld dip.

Runs the default (compiled Zhai explicit) scheme at its default step (``explicit.explicit_step``), the
same scheme at the former fixed 20 us step, the implicit Newmark scheme and the reference (scipy
RK45) in the same process, and prints wall time, integration time, steps, right-hand-side
evaluations, the speed ratio and the differences of the peak contact force and peak sleeper
displacement; then the cost of one model run inside the fit (the fit's own job function).

Targets (issue 12): one run under 0.03 s of integration, >= 100x faster than the reference, peaks
within 0.5 %; the whole ``trackaccel simulate`` process under 0.5 s warm, printed beside its floor (a
``python -c`` importing exactly the libraries the command loads, timed in turn with it in the same
machine state: the target is judged against that floor). (The fits: benchmarks/bench_fit.py; the
batch: benchmarks/bench_batch.py.)

``--grid`` instead checks the default step's accuracy over the whole grid of issue 12: every
vehicle preset x speeds 60-130 km/h x every named defect, the trailing axle from bay 8.5 to 11.3
(the lead wheelset over the weld at 12.2 bays), against RK45 at rtol 1e-6 (one reference per case:
about 4-15 s of CPU each, so the full 240-case grid takes 30-60 min; ``--speeds 60,130`` for a part).

Usage::

    .venv/bin/python benchmarks/bench_model.py [--repeat 5] [--ref-rtol 1e-6] [--json]
    .venv/bin/python benchmarks/bench_model.py --grid [--speeds 60,70,80,90,100,110,120,130] [--json]
    .venv/bin/python benchmarks/bench_model.py --process-only [--process-repeat 7]   # the command vs its floor
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

GRID_SPEEDS = (60, 70, 80, 90, 100, 110, 120, 130)


def _rel(a: float, b: float) -> float:
    return a / b - 1.0


def _fastest(run, repeat: int):
    """Best of ``repeat`` calls of ``run()`` by wall time: (result, wall, cpu) of that call."""
    best = (None, float("inf"), float("inf"))
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        r = run()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < best[1]:
            best = (r, wall, cpu)
    return best


def fit_run_cost(repeat: int) -> dict:
    """Wall and CPU time of one model run as the fit runs it (``trackaccel.fit._peak_job``)."""
    from trackaccel.fit import _peak_job, site_params

    job = (site_params(1, "aqmh4228", 110.0), 35e6)
    _peak_job(job)  # warm-up
    walls, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        _peak_job(job)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return {"case": "fit job: site 1, AQMH 4228, 110 km/h, kb 35 MN/m", "runs": repeat,
            "wall_time_s_median": sorted(walls)[len(walls) // 2], "wall_time_s_min": min(walls),
            "cpu_time_s_median": sorted(cpus)[len(cpus) // 2]}


SIMULATE_ARGS = ["simulate", "--vehicle", "aqmh4228", "--speed", "110", "--kb", "35e6", "--defect", "site1"]

#: Lists the third-party libraries the command has loaded when it is done (run in a child).
_LIBRARIES = r"""
import importlib.util, json, sys
from trackaccel.cli import main
try:
    main(sys.argv[1:], standalone_mode=False)
finally:
    def importable(t):
        try:
            return importlib.util.find_spec(t) is not None
        except ValueError:  # a module made at run time (cython_runtime): nothing to import
            return False
    tops = {m.split(".")[0] for m in list(sys.modules)}
    libs = {t for t in tops if not t.startswith("_") and t not in sys.stdlib_module_names
            and t != "trackaccel" and importable(t)}
    # every public module of those libraries that the command loaded, in load order
    mods = [m for m in list(sys.modules) if m.split(".")[0] in libs
            and not any(p.startswith("_") for p in m.split("."))]
    print("LIBRARIES " + json.dumps({"libraries": sorted(libs), "modules": mods}))
"""


def _command() -> list[str]:
    script = Path(sys.executable).with_name("trackaccel")  # the console script of this environment
    return [str(script)] if script.is_file() else [sys.executable, "-c", "import sys; from trackaccel.cli import main; sys.exit(main())"]


def _timed(cmd: list[str]) -> tuple[float, float]:
    """Wall and CPU [s] (user + system of the child) of one whole process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def process_cost(repeat: int) -> dict:
    """The whole ``trackaccel simulate`` process (warm: numba's cache filled by a first, uncounted
    run) against its floor, a ``python -c`` that imports exactly the third-party modules the
    command has loaded when it ends (every public module of those libraries, listed by running
    the command once in a child; their private modules come with them), started in turn
    (command, floor, command, ...) so that both see the same machine state. Medians of ``repeat``
    pairs; ``over_floor`` is the median of the pairwise differences."""
    out = subprocess.run([sys.executable, "-c", _LIBRARIES, *SIMULATE_ARGS], check=True, capture_output=True,
                         text=True)
    found = json.loads(next(ln for ln in out.stdout.splitlines() if ln.startswith("LIBRARIES "))[10:])
    libs, mods = found["libraries"], found["modules"]
    floor = [sys.executable, "-c", "import importlib\nfor m in " + repr(mods) + ":\n    importlib.import_module(m)"]
    cmd = [*_command(), *SIMULATE_ARGS]
    _timed(cmd)  # warm-up (numba's cache, the file system's)
    _timed(floor)
    pairs = [(_timed(cmd), _timed(floor)) for _ in range(repeat)]

    def med(xs):
        return sorted(xs)[len(xs) // 2]

    return {"command": "trackaccel " + " ".join(SIMULATE_ARGS),
            "floor": f"python -c importing the {len(mods)} public modules of {', '.join(libs)} that the command loads",
            "libraries": libs, "pairs": repeat,
            "command_wall_s": med([c[0] for c, _ in pairs]), "command_cpu_s": med([c[1] for c, _ in pairs]),
            "floor_wall_s": med([f[0] for _, f in pairs]), "floor_cpu_s": med([f[1] for _, f in pairs]),
            "over_floor_wall_s": med([c[0] - f[0] for c, f in pairs]),
            "over_floor_cpu_s": med([c[1] - f[1] for c, f in pairs])}


def grid(speeds: list[float], ref_rtol: float, ref_atol: float, as_json: bool) -> None:
    """Default step against RK45 over presets x speeds x defects (see the module docstring)."""
    from trackaccel.model.defects import NAMED
    from trackaccel.model.params import VEHICLE_PRESETS, default_params
    from trackaccel.model.simulate import simulate

    rows = []
    for v in VEHICLE_PRESETS:
        for sp in speeds:
            for d in NAMED:
                p = default_params(v, speed_kmh=float(sp), start_bay=8.5, end_bay=11.3).replace(defect__name=d)
                fast = simulate(p, energy=False)
                t0 = time.perf_counter()
                ref = simulate(p, method="reference", rtol=ref_rtol, atol=ref_atol, energy=False)
                row = {"vehicle": v, "speed_kmh": sp, "defect": d, "dt_s": fast.dt, "steps": fast.steps,
                       "integration_s": fast.integration_s, "reference_s": time.perf_counter() - t0,
                       "peak_force_kn": ref.peak_contact_force_kn,
                       "min_force_kn": ref.min_contact_force_kn,
                       "peak_force_rel_diff": _rel(fast.peak_contact_force_kn, ref.peak_contact_force_kn),
                       "peak_displacement_rel_diff": _rel(fast.peak_sleeper_displacement_mm,
                                                          ref.peak_sleeper_displacement_mm)}
                rows.append(row)
                if not as_json:
                    print(f"{v:15s} {sp:5.0f} km/h {d:12s} dt {fast.dt:.3g} s  peak force {row['peak_force_kn']:6.1f} kN "
                          f"{100 * row['peak_force_rel_diff']:+.3f} %  displacement "
                          f"{100 * row['peak_displacement_rel_diff']:+.4f} %", flush=True)
    wf = max(rows, key=lambda r: abs(r["peak_force_rel_diff"]))
    wd = max(rows, key=lambda r: abs(r["peak_displacement_rel_diff"]))
    out = {"cases": len(rows), "ref_rtol": ref_rtol, "rows": rows,
           "worst_peak_force_rel_diff": wf["peak_force_rel_diff"],
           "worst_peak_force_case": [wf["vehicle"], wf["speed_kmh"], wf["defect"]],
           "worst_peak_displacement_rel_diff": wd["peak_displacement_rel_diff"],
           "worst_peak_displacement_case": [wd["vehicle"], wd["speed_kmh"], wd["defect"]],
           "target_peaks_within_0.5pct": abs(wf["peak_force_rel_diff"]) < 0.005
           and abs(wd["peak_displacement_rel_diff"]) < 0.005}
    if as_json:
        print(json.dumps(out, indent=2))
        return
    print(f"{len(rows)} cases; worst peak force {100 * out['worst_peak_force_rel_diff']:+.3f} % "
          f"({', '.join(map(str, out['worst_peak_force_case']))}), worst peak displacement "
          f"{100 * out['worst_peak_displacement_rel_diff']:+.4f} % ({', '.join(map(str, out['worst_peak_displacement_case']))}); "
          f"target peaks_within_0.5pct={'PASS' if out['target_peaks_within_0.5pct'] else 'FAIL'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed repeats of the default scheme (best is reported)")
    ap.add_argument("--ref-rtol", type=float, default=1e-6, help="reference RK45 relative tolerance")
    ap.add_argument("--ref-atol", type=float, default=1e-9, help="reference RK45 absolute tolerance [m, m/s]")
    ap.add_argument("--grid", action="store_true", help="accuracy of the default step over the whole grid")
    ap.add_argument("--speeds", default=",".join(map(str, GRID_SPEEDS)), help="grid speeds [km/h], comma list")
    ap.add_argument("--process-repeat", type=int, default=5,
                    help="pairs of (whole trackaccel simulate process, its library floor) to time; 0: none")
    ap.add_argument("--process-only", action="store_true", help="only the simulate process against its floor")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    if a.process_only:
        proc = process_cost(max(1, a.process_repeat))
        proc["load_average_1min"] = os.getloadavg()[0]
        if a.json:
            print(json.dumps(proc, indent=2))
        else:
            for k, v in proc.items():
                print(f"{k:20s} {v}")
        return
    if a.grid:
        grid([float(x) for x in a.speeds.split(",")], a.ref_rtol, a.ref_atol, a.json)
        return

    t0 = time.perf_counter()
    from trackaccel.model.params import default_params
    from trackaccel.model.simulate import simulate

    import_s = time.perf_counter() - t0
    p = default_params("aqmh4228", speed_kmh=110.0, start_bay=1.0, end_bay=18.0).replace(defect__name="site1")

    t0 = time.perf_counter()
    simulate(p, energy=False)  # warm-up: numba compile (or cache load)
    first_call_s = time.perf_counter() - t0

    fast, best_total, best_cpu = _fastest(lambda: simulate(p, energy=False), a.repeat)
    old, old_total, old_cpu = _fastest(lambda: simulate(p, energy=False, dt=2e-5), a.repeat)
    simulate(p, energy=False, scheme="newmark")  # warm-up of the implicit kernel
    nm, nm_best, nm_cpu = _fastest(lambda: simulate(p, energy=False, scheme="newmark"), a.repeat)
    from trackaccel.fit import FIT_DT

    # the fit's evaluation (trackaccel.fit.peak_displacement_mm): Newmark at FIT_DT, no histories
    fe, fe_best, fe_cpu = _fastest(lambda: simulate(p, energy=False, scheme="newmark", dt=FIT_DT,
                                                    store_every=10**9, warn_liftoff=False), a.repeat)
    t0, c0 = time.perf_counter(), time.process_time()
    ref = simulate(p, method="reference", rtol=a.ref_rtol, atol=a.ref_atol, energy=False)
    ref_total, ref_cpu = time.perf_counter() - t0, time.process_time() - c0
    fit = fit_run_cost(a.repeat)
    proc = process_cost(a.process_repeat) if a.process_repeat > 0 else None

    def scheme_row(r, total, cpu):
        return {"wall_time_s": total, "cpu_time_s": cpu, "integration_s": r.integration_s, "steps": r.steps,
                "rhs_evals": r.rhs_evals, "newton_iters": r.newton_iters, "dt_s": r.dt,
                "speed_ratio": ref_total / total,
                "peak_contact_force_kn": r.peak_contact_force_kn,
                "peak_sleeper_displacement_mm": r.peak_sleeper_displacement_mm,
                "min_contact_force_kn": r.min_contact_force_kn,
                "peak_force_rel_diff": _rel(r.peak_contact_force_kn, ref.peak_contact_force_kn),
                "peak_displacement_rel_diff": _rel(r.peak_sleeper_displacement_mm, ref.peak_sleeper_displacement_mm)}

    out = {
        "case": "AQMH 4228, 110 km/h, kb 35 MN/m, site1 weld, trailing axle bay 1 -> 18",
        "import_s": import_s,
        "first_call_s (compile or cache load)": first_call_s,
        "default": scheme_row(fast, best_total, best_cpu),
        "zhai_fixed_20us": scheme_row(old, old_total, old_cpu),
        "newmark": scheme_row(nm, nm_best, nm_cpu),
        "fit_evaluation_newmark_0.2ms": scheme_row(fe, fe_best, fe_cpu),
        "reference": {"method": ref.method, "rtol": a.ref_rtol, "atol": a.ref_atol, "wall_time_s": ref_total,
                      "cpu_time_s": ref_cpu, "integration_s": ref.integration_s, "steps": ref.steps,
                      "rhs_evals": ref.rhs_evals, "peak_contact_force_kn": ref.peak_contact_force_kn,
                      "peak_sleeper_displacement_mm": ref.peak_sleeper_displacement_mm,
                      "min_contact_force_kn": ref.min_contact_force_kn},
        "speed_ratio": ref_total / best_total,
        "cpu_ratio": ref_cpu / best_cpu,
        "fit_evaluation_cpu_ratio": ref_cpu / fe_cpu,
        "fit_run": fit,
        "simulate_process": proc,
        "load_average_1min": os.getloadavg()[0],
        "simulated_time_s": float(fast.t[-1]),
    }
    d = out["default"]
    out["targets"] = {
        "integration_under_0.03s": d["integration_s"] < 0.03,
        "ratio_at_least_100": out["speed_ratio"] >= 100,
        "peaks_within_0.5pct": abs(d["peak_force_rel_diff"]) < 0.005 and abs(d["peak_displacement_rel_diff"]) < 0.005,
    }
    if proc is not None:
        out["targets"]["simulate_process_under_0.5s"] = proc["command_wall_s"] < 0.5
    if a.json:
        print(json.dumps(out, indent=2))
        return
    rf = out["reference"]
    print(out["case"])
    print(f"first call (numba compile or cache load): {first_call_s:.2f} s; imports {import_s:.2f} s")
    for name, key in (("default", "default"), ("zhai 20us", "zhai_fixed_20us"), ("newmark", "newmark"),
                      ("fit eval", "fit_evaluation_newmark_0.2ms")):
        r = out[key]
        print(f"{name:10s}: {r['wall_time_s']:.4f} s wall ({r['integration_s']:.4f} s integrating, "
              f"{r['cpu_time_s']:.4f} s CPU), {r['steps']} steps, {r['rhs_evals']} RHS evals, "
              f"{r['newton_iters']} Newton iterations, dt {r['dt_s']:.3g} s, ratio {r['speed_ratio']:.1f}x, "
              f"peak force {100 * r['peak_force_rel_diff']:+.3f} %, disp {100 * r['peak_displacement_rel_diff']:+.4f} %")
    print(f"reference : {rf['wall_time_s']:.2f} s wall ({rf['cpu_time_s']:.2f} s CPU), {rf['steps']} steps, "
          f"{rf['rhs_evals']} RHS evals ({rf['method']}, rtol {a.ref_rtol:g}); peak force "
          f"{rf['peak_contact_force_kn']:.2f} kN, disp {rf['peak_sleeper_displacement_mm']:.4f} mm")
    print(f"ratio     : {out['speed_ratio']:.1f}x wall, {out['cpu_ratio']:.1f}x CPU (default vs reference); "
          f"simulated {out['simulated_time_s']:.3f} s of travel; load average {out['load_average_1min']:.1f}")
    print(f"fit run   : {fit['wall_time_s_median']:.4f} s wall median ({fit['wall_time_s_min']:.4f} min, "
          f"{fit['cpu_time_s_median']:.4f} s CPU) per model run inside the fit ({fit['case']})")
    if proc is not None:
        print(f"process   : {proc['command']}: {proc['command_wall_s']:.3f} s wall, {proc['command_cpu_s']:.3f} s CPU "
              f"(median of {proc['pairs']}); floor {proc['floor_wall_s']:.3f} s wall, {proc['floor_cpu_s']:.3f} s CPU "
              f"({proc['floor']}); over the floor {proc['over_floor_wall_s']:+.3f} s wall, "
              f"{proc['over_floor_cpu_s']:+.3f} s CPU")
    print("targets   :", ", ".join(f"{k}={'PASS' if v else 'FAIL'}" for k, v in out["targets"].items()))


if __name__ == "__main__":
    main()
