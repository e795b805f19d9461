"""Camera RAW files (the formats LibRaw reads, via rawpy) decoded to linear half-size images.

Decoding (the seed's ``dcraw -h``, §3.4.1, made linear): LibRaw unpacks the raw CFA data; each
2 × 2 CFA block becomes one pixel, the mean of its photosites of the chosen colour after
subtracting each one's black level ("gray": all four). The result is a half-size, linear
``uint16`` image in raw counts (no demosaicing, white balance, colour matrix or gamma), so
intensities stay proportional to light as laser-sheet and stripe detection need. ``dcraw -h``
also halves the size by taking each 2 × 2 block as one pixel, but then applies white balance,
colour conversion and gamma.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import rawpy

RAW_EXTENSIONS = (".cr2", ".cr3", ".nef", ".arw", ".dng", ".raf", ".orf", ".rw2", ".pef")
RAW_CHANNELS = ("gray", "r", "g", "b")


def decode_raw_half_size(path: str | Path,
                         channel: str = "gray") -> tuple[np.ndarray, dict[str, Any]]:
    """Decode a RAW file to a half-size linear image (see the module docstring).

    Parameters
    ----------
    path
        The RAW file.
    channel
        "gray": the mean of each block's four photosites; "r", "g", "b": of its photosites
        of that colour (both greens for "g").

    Returns
    -------
    image
        ``uint16`` (rows // 2, cols // 2): black-subtracted, rounded mean per 2 × 2 CFA block.
    info
        ``cfa_pattern`` (e.g. ``"RGGB"``), ``black_levels``, ``white_level``, ``raw_shape``
        and ``exposure_s`` (from EXIF; 0.0 when the file has none).

    Raises
    ------
    rawpy.LibRawError
        When LibRaw cannot read or unpack the file.
    ValueError
        When the file holds no single-plane CFA image (e.g. a linear DNG), or has no
        photosites of ``channel``.
    """
    if channel not in RAW_CHANNELS:
        raise ValueError(f"channel must be one of {RAW_CHANNELS}, got {channel!r}")
    with rawpy.imread(str(path)) as raw:
        visible = raw.raw_image_visible
        if visible.ndim != 2 or visible.shape[0] < 2 or visible.shape[1] < 2:
            raise ValueError(f"no CFA raw image (raw data of shape {visible.shape})")
        rows, cols = visible.shape[0] // 2 * 2, visible.shape[1] // 2 * 2
        black_levels = np.asarray(raw.black_level_per_channel, dtype=np.int32)
        colour_index = raw.raw_colors_visible[:rows, :cols]
        black = black_levels[colour_index]
        signal = np.clip(visible[:rows, :cols].astype(np.int32) - black, 0, None)
        colours = raw.color_desc.decode("ascii", "replace")
        if channel == "gray":
            chosen = np.ones(signal.shape, bool)
        else:
            letters = np.array(list(colours))
            chosen = letters[colour_index] == channel.upper()
        blocks = (rows // 2, 2, cols // 2, 2)
        block_sums = np.where(chosen, signal, 0).reshape(blocks).sum(axis=(1, 3))
        counts = chosen.reshape(blocks).sum(axis=(1, 3))
        if not counts.all():
            raise ValueError(f"the CFA pattern {colours!r} has no {channel.upper()} photosite "
                             "in every 2 × 2 block")
        image = ((block_sums + counts // 2) // counts).astype(np.uint16)   # rounded mean
        info = {"cfa_pattern": "".join(colours[i] for i in raw.raw_pattern.flat)
                if raw.raw_pattern is not None else None,
                "black_levels": black_levels.tolist(), "white_level": int(raw.white_level),
                "raw_shape": list(visible.shape), "exposure_s": float(raw.other.shutter_speed)}
    return image, info


def libraw_reason(exc: Exception) -> str:
    """LibRaw's reason for a failed read, as one line of text."""
    reason = exc.args[0] if exc.args else type(exc).__name__
    text = reason.decode("utf-8", "replace") if isinstance(reason, bytes) else str(reason)
    return f"{type(exc).__name__}: {text}"
