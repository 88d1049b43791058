"""The default displacement method (whole-run model fit) against synthetic ground truth (issue 4).

Four catalog runs, one per site (1-4) at 90-130 km/h, with the bundled model as the truth and
the realistic 1990 tape chain: the committed R81 (site 1, 100 km/h) and R94 (site 2, 130 km/h),
seed 1990, and R116 (site 3, 110 km/h) and R120 (site 4, 90 km/h) synthesised here with seed 11.
The stored error quantiles come from the study's seeds 1 and 2
(:data:`trackaccel.accuracy.QUANTILE_SEEDS`), so every window here is out of sample. They go
through the batch with its defaults: tone calibration, one model fit per run record, each
window's vehicle peaks read off it. The same recordings through ``--preset thesis`` measure the
thesis's loss.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from trackaccel import accuracy
from trackaccel.batch import read_results, run_batch
from trackaccel.catalog import load_catalog
from trackaccel.cli import main
from trackaccel.estimate.methods import CONTEXT_FREE_PRESET, DEFAULT_PRESET, PRESETS, resolve_params
from trackaccel.io import read, write_parquet
from trackaccel.record import ChannelMeta, Record
from trackaccel.signal.integrate import SIGNAL_REGISTRY
from trackaccel.synth.recording import read_truth, write_run, write_tone

REPO = Path(__file__).resolve().parents[2]

SEED = 11
COMMITTED_SEED = 1990  # raw/recordings (scripts/make_recordings.py)
#: Runs synthesised here (site 3 at 110 km/h, site 4 at 90 km/h; test day 3).
RUNS = (116, 120)
COMMITTED = ("R81.txt", "R81.truth.parquet", "R94.txt", "R94.truth.parquet", "R67_tone.txt", "R85_tone.txt")


@pytest.fixture(scope="module")
def batches(tmp_path_factory):
    # serial throughout: a process pool forked inside a pytest-xdist worker can deadlock
    assert SEED not in accuracy.QUANTILE_SEEDS and COMMITTED_SEED not in accuracy.QUANTILE_SEEDS
    rec = tmp_path_factory.mktemp("rec")
    for name in COMMITTED:
        (rec / name).symlink_to(REPO / "raw" / "recordings" / name)
    cat = load_catalog()
    for run in RUNS:
        write_run(cat, run, rec, seed=SEED, source="model", noise="realistic", truth_acc=False)
    write_tone(load_catalog(), 3, rec, seed=SEED)
    out = tmp_path_factory.mktemp("out")
    default = run_batch(rec, out=out / "default", executor="serial", csv=False)
    thesis = run_batch(rec, out=out / "thesis", preset="thesis", executor="serial", csv=False)
    return default, read_results(out / "default"), thesis, read_results(out / "thesis")


def test_registry_defaults():
    """The estimation layer's registry defaults to the model fit; the signal layer's has no
    model fit at all (it does not import the model) and defaults to the FFT route."""
    assert resolve_params()[0] == DEFAULT_PRESET == "model-fit"
    assert "model-fit" not in SIGNAL_REGISTRY.methods and "model-fit" not in SIGNAL_REGISTRY.presets
    assert SIGNAL_REGISTRY.default_preset == CONTEXT_FREE_PRESET
    assert CONTEXT_FREE_PRESET in PRESETS and CONTEXT_FREE_PRESET in accuracy.ERROR_QUANTILES
    # every reported method has study quantiles from seeds other than this file's
    for name in ("model-fit", "thesis", CONTEXT_FREE_PRESET):
        assert SEED not in accuracy.ERROR_STATS[name]["seeds"]


def _check_whole_run_model_fit(batches):
    res, df, _, _ = batches
    assert res.failed == [] and res.method == "model-fit" and res.preset == "model-fit"
    assert set(df["method"].unique()) == {"model-fit"}
    assert sorted(df["site"].unique()) == [1, 2, 3, 4]
    assert df.height >= 100  # vehicle peaks (two per pair window)


def _check_accuracy(batches):
    """Mean absolute relative error of every vehicle peak (106 of them).

    The study documents MARE 7.0 % for the whole-run fit at realistic noise (84 windows, seeds 1
    and 2, ten-vehicle trains) and the issue's target is 5 %. On the catalog's consists (longer
    mixed trains, more bogies for the one stiffness) the fit reaches 4.1 % with this seed; the
    target is asserted, and each site stays under the study's noise-limited 97.5 % quantile
    of a single window's error (+21.4 %, rounded up to 30 %) on average by a wide margin.
    """
    _, df, _, _ = batches
    e = df["rel_error"].to_numpy()
    assert np.isfinite(e).all()
    mare = float(np.mean(np.abs(e)))
    assert mare <= 0.05, mare
    assert abs(float(np.mean(e))) <= 0.05  # bias (study: +4.2 %)
    for site in (1, 2, 3, 4):
        es = df.filter(df["site"] == site)["rel_error"].to_numpy()
        assert np.mean(np.abs(es)) <= 0.08, (site, np.mean(np.abs(es)))  # study per site: 5-14 %
    # the study's noise-limited 97.5 % quantile of one window's error is 21 %; 30 % rounds it up
    # (written here, not read from accuracy.DEFAULT_WINDOW_BOUND: the test states its own bound)
    assert np.max(np.abs(e)) <= 0.30


def _check_coverage(batches):
    """The 95 % intervals cover >= 90 % of the 106 out-of-sample peaks (binomial: 95 % nominal
    over 106 gives < 90 % with probability ~2 %). They combine the fit's own uncertainty with the
    model error (its stand-in: the study's quantiles), so each is at least as wide as the study's
    quantiles alone, and one run's windows share one relative interval (one fit)."""
    _, df, _, _ = batches
    lo, hi = df["peak_low_mm"].to_numpy(), df["peak_high_mm"].to_numpy()
    t, p = df["true_peak_mm"].to_numpy(), df["peak_displacement_mm"].to_numpy()
    # the study's model-fit quantiles (docs/accuracy.md: q025 = -8.75 %, q975 = +21.4 %), written
    # here rounded toward zero, so the bound is at most 1e-4 looser than the stored ones
    q_lo, q_hi = -0.0874, 0.2141
    assert np.all(lo <= p / (1 + q_hi)) and np.all(hi >= p / (1 + q_lo))
    for run in df["run"].unique():
        sub = df.filter(df["run"] == run)
        ratio = sub["peak_high_mm"].to_numpy() / sub["peak_low_mm"].to_numpy()
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
    cover = float(np.mean((t >= lo) & (t <= hi)))
    assert cover >= 0.90, cover


def _check_thesis_loss(batches):
    """The thesis's 15 Hz route keeps a fifth to a third of the true peak.

    Study: 16.8 % kept on average (range 4-47 %); on the catalog's windows, whose vehicle parts
    are shorter than the study's whole pair windows, about 30 %. The loss is the method's (the
    15 Hz high-pass removes the quasi-static deflection), so the bound is wide but one-sided:
    a thesis peak never reaches 75 % of the truth here (max 62 %).
    """
    _, _, res, df = batches
    assert res.failed == [] and set(df["preset"].unique()) == {"thesis"}
    kept = df["peak_down_mm"].to_numpy() / df["true_peak_mm"].to_numpy()
    assert 0.15 <= float(np.mean(kept)) <= 0.40, float(np.mean(kept))
    assert float(np.max(kept)) < 0.75
    # the same peaks by the default: the thesis's error is an order of magnitude larger
    _, dflt, _, _ = batches
    e_thesis = np.abs(kept - 1).mean()
    e_default = np.abs(dflt["rel_error"].to_numpy()).mean()
    assert e_thesis > 10 * e_default, (e_thesis, e_default)


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_process_cli_on_a_committed_recording(tmp_path):
    """``trackaccel process``: model fit from the record's run, ``--run``, and the context-free
    fallback with its caveat (stderr, one line; JSON).

    Its own test (it used to take the factor from the batch fixture): the factor is the record's
    true one to 2 decimals (1e-6 relative), where the batch's tone calibration finds it to 0.01 %
    (docs/accuracy.md), so the check is the same and needs no batch.
    """
    src = REPO / "raw" / "recordings" / "R81.txt"
    factor = round(float(read(src).meta.extra["true_factor"]), 2)
    _, disp, _ = read_truth(REPO / "raw" / "recordings" / "R81.truth.parquet")
    true_peak = 1e3 * float(np.max(np.abs(disp)))

    def run(*args):
        return CliRunner().invoke(main, ["process", *map(str, args), "--factor", str(factor), "--json"])

    r = run(src)
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    for key in ("peak_down_mm", "peak_up_mm", "peak_displacement_mm", "fs_hz", "n_samples", "parameters",
                "method", "preset", "caveat", "peak_interval_mm"):
        assert key in d
    # the model fit's only caveat is a wide interval (issue 10 item 3: say when it says little)
    assert (d["method"], d["preset"]) == ("model-fit", "model-fit")
    assert d["caveat"] is None or d["caveat"].startswith("the 95 % interval spans a factor of")
    lo, hi = d["peak_interval_mm"]
    assert lo <= true_peak <= hi and abs(d["peak_down_mm"] / true_peak - 1) < 0.30  # as _check_accuracy
    # stderr holds at most the model fit's wide-interval caveat (issue 10 item 3), one line
    assert r.stderr == "" or ("the 95 % interval spans a factor of" in r.stderr
                              and len(r.stderr.strip().splitlines()) == 1)
    # the same samples without run metadata: context-free, caveat on stderr and in the JSON
    rec = read(src)
    bare = tmp_path / "bare.parquet"
    write_parquet(Record(rec.samples, rec.fs, units="V", meta=ChannelMeta()), bare)
    r = run(bare)
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    # the context-free route chose its method for this record (estimate_context_free)
    assert d["method"] == d["context_free"]["method"] and d["preset"] == d["context_free"]["preset"]
    assert d["caveat"] and len(r.stderr.strip().splitlines()) == 1
    assert d["caveat"] in r.stderr and "noise" in d and "noise_floor_mm" in d
    # --run gives the context back; the user's --speed replaces the catalog's
    r = run(bare, "--run", "81")
    d = json.loads(r.stdout)
    assert d["method"] == "model-fit" and d["context"]["site"] == 1
    assert d["caveat"] is None or d["caveat"].startswith("the 95 % interval spans a factor of")
    assert d["context"]["from"] == "catalog run 81" and abs(d["speed_kmh"] / 100.0 - 1) < 0.08
    # --preset thesis: the thesis's steps, its loss
    d = json.loads(run(src, "--preset", "thesis").stdout)
    assert d["preset"] == "thesis" and d["parameters"]["highpass_hz"] == 15.0 and d["peak_down_mm"] < 0.5 * true_peak
    # an unknown run given explicitly is an error, one line
    r = CliRunner().invoke(main, ["process", str(bare), "--factor", "1", "--run", "999"])
    assert r.exit_code == 2 and "run 999" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow  # the fixture: two synthesised runs, then 4 runs x 2 presets through the batch
def test_default_method_on_synthetic_runs(batches):
    """Every check on the one set of batches (one test, so pytest-xdist builds the fixture once)."""
    _check_whole_run_model_fit(batches)
    _check_accuracy(batches)
    _check_coverage(batches)
    _check_thesis_loss(batches)
