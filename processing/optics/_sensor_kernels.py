"""Compiled quantisation of `processing.optics.sensor.expose` (numba; used when installed):
the numpy expression's float32 operations in the same order, in one pass (equal bit for bit,
tested)."""
import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def quantise(shot, read, read_noise, gain, black, max_dn, out):
    """``clip(rint((shot + read·read_noise)·gain + black), 0, max_dn)`` as ``uint16``."""
    zero = np.float32(0.0)
    for i in range(shot.shape[0]):
        counts = (np.float32(shot[i]) + read[i] * read_noise) * gain + black
        out[i] = np.uint16(min(max(np.rint(counts), zero), max_dn))
