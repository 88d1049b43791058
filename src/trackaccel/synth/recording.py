"""A synthetic recording of one catalog run, with its ground truth.

For a digitised run of the catalog: every bogie of that test day's consist passes the
instrumented sleeper at the run's logged speed over the run's site; the true sleeper displacement
and acceleration at 32 kHz are the sum of the per-bogie responses (:mod:`.response`); the
acceleration goes through the measurement chain (:mod:`.chain`); the digitised volts are written
as a CTRAN-style text file and the truth beside it as ``<base>.truth.parquet``.

Placement in time (documented decision): the bogies are placed so that the catalog's bogie
windows line up, not from vehicle lengths (the consist gives no lengths and the logged speeds are
"estimated"). Each window boundary between the window holding a vehicle's leading bogie and the
one holding its trailing bogie is taken as the vehicle's centre (the listing cuts windows mid
vehicle, where the sleeper is at rest); the bogies sit at the centre -/+ half the bogie centres
(Table 4.8: 10.363 m GM, 14.935 m wagons) divided by the speed. Vehicles without windows (run 91
F-T) are spaced evenly between their neighbours. AQYY 18's articulated bogies sit at the centres
of their own windows, bogie 1 one bogie-spacing ahead of bogie 2.

Superposing per-bogie responses is an approximation (each bogie is simulated alone on the
track; the bogies of coupled vehicles, 2-3 m apart, interact through the rail only
quasi-statically in the sum). It is exact for the linear beam source.

References
----------
Thesis 4.4, 4.7 (digitisation), Appendix 3 (consists, run log, digitised data listing).
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from trackaccel.bogie_plan import (  # noqa: F401  (re-exported: the plan moved beside the catalog)
    BOGIE_CENTRES_M,
    FS,
    LOCO_CLASSES,
    TAIL_S,
    PlacedBogie,
    RunPlan,
    plan_run,
    vehicle_model,
)
from trackaccel.errors import InputError, ParameterError
from trackaccel.fsutil import atomic_path
from trackaccel.io import write_ctran
from trackaccel.model.params import SITE_KB, TrackParams
from trackaccel.provenance import params_hash, path_label
from trackaccel.record import ChannelMeta, Record, Step
from trackaccel.synth.chain import TAPE_LEVELS, ChainParams, chain_preset, measure, tone
from trackaccel.synth.response import BogieSpec, bogie_response

log = logging.getLogger("trackaccel")

@dataclass(frozen=True)
class Truth:
    """The true sleeper motion of a synthetic run [m], [m/s^2] at 32 kHz, positive UP.

    The sleeper's deflection under a bogie is negative; ``bogie_peaks`` give each bogie's own
    downward peak as a positive magnitude.
    """

    disp: np.ndarray
    acc: np.ndarray
    fs: float
    bogie_peaks: tuple[dict[str, Any], ...]


def truth_for_plan(plan: RunPlan, *, source: str = "beam", kb: float | None = None,
                   zeta_b: float | None = None, progress=None) -> Truth:
    """Superpose the per-bogie responses of a plan into the run's true displacement/acceleration."""
    n = plan.n_samples
    disp = np.zeros(n)
    acc = np.zeros(n)
    peaks = []
    items = plan.bogies if progress is None else progress(plan.bogies)
    for b in items:
        r = bogie_response(BogieSpec(b.preset, b.axle_load_t, b.owner), plan.speed_kmh, plan.site,
                           kb, FS, source, zeta_b)
        i0 = int(round((b.t_centre_s + r.t[0]) * FS))
        j0, j1 = max(i0, 0), min(i0 + r.t.size, n)
        if j1 <= j0:
            continue
        disp[j0:j1] += r.disp[j0 - i0:j1 - i0]
        acc[j0:j1] += r.acc[j0 - i0:j1 - i0]
        # a response cut by the end of the record leaves its displacement there: keep it at rest
        peaks.append({**b.to_dict(), "peak_down_m": float(np.max(r.disp)),
                      "axle_load_model_t": r.info["axle_load_t"]})
    # the accelerometer's sensitive axis points up (trackaccel's convention: displacement positive
    # up, the deflection under load is negative); the responses are computed positive down
    return Truth(disp=-disp, acc=-acc, fs=FS, bogie_peaks=tuple(peaks))


def _run_seed(seed: int, run: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed), int(run)])


@dataclass(frozen=True)
class SynthResult:
    """Paths and summary of one written synthetic run or tone."""

    run: int
    kind: str
    path: Path
    truth_path: Path | None
    n_samples: int
    n_clipped: int
    true_factor: float
    peak_true_mm: float | None
    seed: int
    noise: str

    def to_dict(self) -> dict[str, Any]:
        return dict(run=self.run, kind=self.kind, path=str(self.path),
                    truth_path=str(self.truth_path) if self.truth_path else None,
                    n_samples=self.n_samples, n_clipped=self.n_clipped, true_factor=self.true_factor,
                    peak_true_mm=self.peak_true_mm, seed=self.seed, noise=self.noise)


def synthesize_run(catalog, run: int, *, seed: int = 1990, noise: str = "realistic",
                   chain: ChainParams | None = None, source: str = "beam"):
    """The digitised Record and the Truth of one run, without writing anything.

    Returns
    -------
    record : Record [V]
    truth : Truth
    plan : RunPlan
    chain : ChainParams
    """
    plan = plan_run(catalog, run)
    chain = chain or chain_for_test(plan.test, noise)
    truth = truth_for_plan(plan, source=source)
    out = measure(truth.acc, chain, _run_seed(seed, run))
    meta = ChannelMeta(run=run, site=plan.site, channel=16, position=plan.position, tape=plan.tape,
                       date=plan.date, source="",
                       extra={"synthetic": True, "speed_kmh": plan.speed_kmh, "test": plan.test,
                              "seed": int(seed), "noise": noise, "response_source": source,
                              "true_factor": out.info["true_factor"]})
    step = Step("synth", {"seed": int(seed), "noise": noise, "source": source,
                          "chain_hash": params_hash(chain.to_dict()), "n_clipped": out.n_clipped})
    rec = Record(samples=out.volts, fs=FS, units="V", meta=meta, history=(step,))
    if out.n_clipped:
        log.warning("run %s: %d samples clipped at the digitiser", run, out.n_clipped)
    return rec, truth, plan, chain, out


#: Table 4.2 per test day: replayed tone peaks (+, -) [V]. Test 4 has no row: the mean of the
#: three is used.
TABLE_4_2 = {1: (0.6925, -0.7705), 2: (0.7128, -0.7542), 3: (0.6803, -0.7949)}


def chain_for_test(test: int, noise: str = "realistic", **overrides: Any) -> ChainParams:
    """The chain of a test day: tape gain and offset from that day's Table 4.2 tone peaks.

    Only the levels recorded on tape (:data:`trackaccel.synth.chain.TAPE_LEVELS`) take the day's
    tape gain and offset; ``digital-24bit`` has no tape and is the level's own chain.
    """
    if noise not in TAPE_LEVELS:
        return chain_preset(noise, **overrides)
    if test in TABLE_4_2:
        vp, vn = TABLE_4_2[test]
    else:
        vp = float(np.mean([a for a, _ in TABLE_4_2.values()]))
        vn = float(np.mean([b for _, b in TABLE_4_2.values()]))
    gain = (vp - vn) / (2 * 1.414)
    offset = (vp + vn) / 2
    return chain_preset(noise, tape_gain=gain, tape_offset_v=offset, **overrides)


def _write_truth(path: Path, truth: Truth, meta: dict[str, Any], *, with_acc: bool = True) -> None:
    """Truth table: ``disp_m`` (float32; 7 significant digits, nm on mm) and optionally
    ``acc_m_s2`` (float32); the time axis is ``arange(n) / fs`` (``fs_hz`` in the metadata)."""
    cols = {"disp_m": truth.disp.astype(np.float32)}
    if with_acc:
        cols["acc_m_s2"] = truth.acc.astype(np.float32)
    tbl = pa.table(cols)
    meta = {**meta, "fs_hz": truth.fs, "n_samples": int(truth.disp.size)}
    tbl = tbl.replace_schema_metadata({b"trackaccel.truth": json.dumps(meta, default=str).encode()})
    with atomic_path(path) as tmp:
        pq.write_table(tbl, tmp, compression="zstd", compression_level=9)


def read_truth(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """(time [s], true displacement [m, positive up], metadata) of a ``.truth.parquet`` file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "truth file not found")
    try:
        tbl = pq.read_table(p)
        meta = json.loads(tbl.schema.metadata[b"trackaccel.truth"])
        disp = tbl["disp_m"].to_numpy().astype(np.float64)
        if "time_s" in tbl.column_names:
            t = tbl["time_s"].to_numpy()
        else:
            t = np.arange(disp.size) / float(meta["fs_hz"])
        return t, disp, meta
    except (KeyError, TypeError, ValueError, OSError) as exc:
        raise InputError(p, f"not a trackaccel truth file ({exc})") from None


def write_run(catalog, run: int, out_dir: str | os.PathLike[str], *, seed: int = 1990,
              noise: str = "realistic", source: str = "beam", time_decimals: int = 8,
              value_digits: int = 7, truth_acc: bool = True) -> SynthResult:
    """Synthesise one run and write ``R<run>.txt`` (CTRAN-style) and ``R<run>.truth.parquet``.

    Parameters
    ----------
    catalog : trackaccel.catalog.Catalog
    run : int
        A digitised run of the catalog (one with windows).
    out_dir : path
    seed : int
        Seed; the run number is mixed in, so every run of a set differs and each is reproducible.
    noise : str
        A level of :data:`trackaccel.synth.chain.NOISE_LEVELS` (``none``, ``digital-24bit``,
        ``quiet-tape``, ``fm-tape`` = ``realistic``, ``low``).
    source : {"beam", "model"}
        Where the true response comes from (:func:`.response.bogie_response`).
    time_decimals, value_digits : int
        Text precision (fewer decimals keep the committed set small; the reader accepts the
        resulting jitter of the time column).
    truth_acc : bool
        Also keep the true acceleration in the truth file (the committed set leaves it out).

    References
    ----------
    Thesis 4.7, Appendix 3.
    """
    rec, truth, plan, chain, out = synthesize_run(catalog, run, seed=seed, noise=noise, source=source)
    out_dir = Path(out_dir)
    base = out_dir / f"R{run}"
    path = base.with_suffix(".txt")
    tpath = Path(str(base) + ".truth.parquet")
    rec = Record(samples=rec.samples, fs=rec.fs, units=rec.units,
                 meta=rec.meta.replace(source=path_label(Path.cwd())(path), extra={**rec.meta.extra, "truth": tpath.name}),
                 history=rec.history, t0=rec.t0)
    meta = {"synthetic": True, "run": run, "site": plan.site, "test": plan.test,
            "speed_kmh": plan.speed_kmh, "seed": int(seed), "noise": noise, "response_source": source,
            "units": {"time_s": "s", "disp_m": "m (positive up: deflection is negative)", "acc_m_s2": "m/s^2 (positive up)"},
            "chain": chain.to_dict(), "chain_info": out.info, "true_factor": out.info["true_factor"],
            "bogies": list(truth.bogie_peaks), "kb_n_per_m": None,
            "model": _model_summary(source, plan.site)}
    _write_truth(tpath, truth, meta, with_acc=truth_acc)
    write_ctran(rec, path, time_decimals=time_decimals, value_digits=value_digits)
    return SynthResult(run=run, kind="run", path=path, truth_path=tpath, n_samples=rec.n,
                       n_clipped=out.n_clipped, true_factor=out.info["true_factor"],
                       peak_true_mm=float(-truth.disp.min() * 1e3), seed=int(seed), noise=noise)


def _model_summary(source: str, site: int) -> dict[str, Any]:
    tp = TrackParams(kb=SITE_KB[site])
    return {"source": source, "track": {k: getattr(tp, k) for k in ("mr", "EIr", "ms", "spacing", "kp", "zeta_p", "kb", "zeta_b")}}


def write_tone(catalog, test: int, out_dir: str | os.PathLike[str], *, seed: int = 1990,
               noise: str = "realistic", duration_s: float = 1.0, time_decimals: int = 8,
               value_digits: int = 7) -> SynthResult:
    """Write the test day's calibration run (``R<run>_tone.txt``) with its true factor in the header."""
    day = catalog.test_days.filter(catalog.test_days["test"] == test)
    if day.height == 0:
        raise ParameterError(f"test {test} is not a test day of the catalog (1-4)")
    run = int(day["calibration_run"][0])
    info = catalog.run_info(run)
    chain = chain_for_test(test, noise)
    out = tone(chain, _run_seed(seed, run), duration_s=duration_s)
    path = Path(out_dir) / f"R{run}_tone.txt"
    meta = ChannelMeta(run=run, site=info.site, channel=16, position="1 VRMS calibration tone",
                       tape=str(info.tape or ""), date=str(info.date), source=path_label(Path.cwd())(path),
                       extra={"synthetic": True, "test": test, "seed": int(seed), "noise": noise,
                              "true_factor": out.info["true_factor"], "tone_hz": out.info["tone_hz"],
                              "chain": chain.to_dict()})
    rec = Record(samples=out.volts, fs=FS, units="V", meta=meta,
                 history=(Step("synth_tone", {"seed": int(seed), "noise": noise,
                                              "chain_hash": params_hash(chain.to_dict())}),))
    write_ctran(rec, path, time_decimals=time_decimals, value_digits=value_digits)
    return SynthResult(run=run, kind="tone", path=path, truth_path=None, n_samples=rec.n,
                       n_clipped=out.n_clipped, true_factor=out.info["true_factor"], peak_true_mm=None,
                       seed=int(seed), noise=noise)
