"""Realistic synthetic recordings with ground truth (the original waveforms do not survive).

``chain``: the 1990 measurement chain (sensor, charge amplifier, FM tape, hum, 12-bit digitiser).
``response``: the true sleeper response to one bogie (the bundled model, or a fast beam stand-in).
``recording``: a whole catalog run: every bogie of the day's consist placed in time, through the
chain, written as a CTRAN-style text file with the truth beside it.
"""

from trackaccel.synth.chain import ChainParams, chain_preset, measure, tone, true_factor

__all__ = ["ChainParams", "chain_preset", "measure", "tone", "true_factor"]
