"""The real-time multisine engine: phase accumulators, per-sample ramps, fades.

`MultisineEngine` is the render callback an `AudioOut` calls with each block (``engine(out)``).
It keeps one phase accumulator per term, so the signal is phase-continuous across blocks of
any size; every parameter change ramps linearly per sample over ``ramp_s`` (≥ 20 ms); start and
stop fade over ``fade_s``. The callback does bounded, vectorised work on preallocated buffers:
no locks, no logging, no allocation beyond numpy views. New parameters are handed over by
replacing one tuple (an atomic reference swap), so the control thread never blocks the audio
thread and the newest setting always wins.

Channel c holds terms ``c·max_terms … (c+1)·max_terms − 1``; the studio plays x waves on the
left channel (0) and y waves on the right (1).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

MIN_RAMP_S = 0.02


class MultisineEngine:
    """Sum-of-sinusoids synthesis per channel, with click-free changes.

    Parameters
    ----------
    samplerate
        Output sample rate (Hz), default 48000.
    channels, max_terms
        Channels and sine terms per channel the buffers are sized for.
    ramp_s
        Duration of the per-sample linear ramp of any change (at least 20 ms).
    fade_s
        Fade-in and fade-out duration.
    max_block
        Frames computed per pass; longer blocks are rendered in several passes.
    """

    def __init__(self, samplerate: int = 48000, *, channels: int = 2, max_terms: int = 16,
                 ramp_s: float = 0.05, fade_s: float = 0.1, max_block: int = 1024):
        if samplerate < 1 or channels < 1 or max_terms < 1 or max_block < 1:
            raise ValueError(f"samplerate, channels, max_terms, max_block must be positive, got "
                             f"{samplerate!r}, {channels!r}, {max_terms!r}, {max_block!r}")
        if not ramp_s >= MIN_RAMP_S:
            raise ValueError(f"ramp_s must be at least {MIN_RAMP_S} s, got {ramp_s!r}")
        if not fade_s > 0:
            raise ValueError(f"fade_s must be > 0, got {fade_s!r}")
        self.samplerate = int(samplerate)
        self.channels, self.max_terms = int(channels), int(max_terms)
        self.ramp_s, self.fade_s = float(ramp_s), float(fade_s)
        n = self.channels * self.max_terms
        self._ramp_frames = max(int(round(ramp_s * samplerate)), 1)
        self._fade_step = 1.0 / max(int(round(fade_s * samplerate)), 1)
        # state of the accumulators and ramps (audio thread only)
        self._phase = np.zeros(n)
        self._freq_from, self._freq_to = np.zeros(n), np.zeros(n)
        self._amp_from, self._amp_to = np.zeros(n), np.zeros(n)
        self._ramp_pos = self._ramp_frames
        self._gain, self._gain_dir = 0.0, 0
        self._applied = 0
        self.frames_rendered = 0
        # handed over from the control thread: (sequence, freqs, amps) and fade direction
        self._target: tuple[int, np.ndarray, np.ndarray] = (0, self._freq_to, self._amp_to)
        self._sequence = 0
        self._fade_request: tuple[int, int] = (0, 0)
        self._fade_applied = 0
        # preallocated work buffers
        self._max_block = int(max_block)
        self._k = np.arange(1, max_block + 1, dtype=float)[:, None]
        self._r = np.empty((max_block, 1))
        self._freq = np.empty((max_block, n))
        self._amp = np.empty((max_block, n))
        self._sum = np.empty((max_block, self.channels))
        self._fade = np.empty((max_block, 1))
        self._select = np.zeros((n, self.channels))
        for c in range(self.channels):
            self._select[c * self.max_terms:(c + 1) * self.max_terms, c] = 1.0

    # -- control side (any thread) -----------------------------------------------------------
    def _layout(self, values: ArrayLike, name: str) -> np.ndarray:
        array = np.asarray(values, dtype=float)
        if array.ndim != 2 or array.shape[0] != self.channels or array.shape[1] > self.max_terms:
            raise ValueError(f"{name} must have shape ({self.channels}, ≤{self.max_terms}), "
                             f"got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} must be finite")
        flat = np.zeros(self.channels * self.max_terms)
        for c in range(self.channels):
            flat[c * self.max_terms:c * self.max_terms + array.shape[1]] = array[c]
        return flat

    def set_terms(self, frequencies_hz: ArrayLike, amplitudes: ArrayLike) -> None:
        """Ramp to new terms (arrays of shape (channels, terms)); phases stay continuous."""
        freqs = self._layout(frequencies_hz, "frequencies_hz")
        amps = self._layout(amplitudes, "amplitudes")
        if np.any(freqs < 0) or np.any(freqs >= self.samplerate / 2):
            raise ValueError(f"frequencies_hz must lie within 0 … {self.samplerate / 2} Hz")
        self._sequence += 1
        self._target = (self._sequence, freqs, amps)     # one reference swap: atomic

    def reset(self, frequencies_hz: ArrayLike, amplitudes: ArrayLike,
              phases_rad: ArrayLike | None = None) -> None:
        """Set terms and start phases at once (only while not playing: no ramp)."""
        if self.playing:
            raise RuntimeError("reset() while playing would click; use set_terms()")
        freqs = self._layout(frequencies_hz, "frequencies_hz")
        amps = self._layout(amplitudes, "amplitudes")
        phases = (np.zeros_like(freqs) if phases_rad is None
                  else self._layout(phases_rad, "phases_rad"))
        self._phase[:] = phases
        self._freq_from[:] = self._freq_to[:] = freqs
        self._amp_from[:] = self._amp_to[:] = amps
        self._ramp_pos = self._ramp_frames
        self._sequence += 1
        self._applied = self._sequence
        self._target = (self._sequence, freqs, amps)

    def fade_in(self) -> None:
        self._fade_request = (self._fade_request[0] + 1, 1)

    def fade_out(self) -> None:
        self._fade_request = (self._fade_request[0] + 1, -1)

    @property
    def gain(self) -> float:
        """Current fade gain (0 … 1)."""
        return self._gain

    @property
    def playing(self) -> bool:
        """True unless fully faded out (or never faded in)."""
        sequence, direction = self._fade_request
        requested_in = sequence != self._fade_applied and direction > 0
        return self._gain > 0.0 or self._gain_dir > 0 or requested_in

    # -- audio side ----------------------------------------------------------------------------
    def __call__(self, out: np.ndarray) -> None:
        """Fill ``out`` (frames × channels) with the next frames of the signal."""
        frames = out.shape[0]
        start = 0
        while start < frames:
            stop = min(frames, start + self._max_block)
            self._render(out[start:stop])
            start = stop
        self.frames_rendered += frames

    def _take_requests(self) -> None:
        sequence, freqs, amps = self._target
        if sequence != self._applied:
            # start the ramp from where the signal is now
            r = min(self._ramp_pos / self._ramp_frames, 1.0)
            current_f = self._freq_from + (self._freq_to - self._freq_from) * r
            current_a = self._amp_from + (self._amp_to - self._amp_from) * r
            self._freq_from[:] = current_f
            self._amp_from[:] = current_a
            self._freq_to[:] = freqs
            self._amp_to[:] = amps
            silent = current_a == 0.0            # a term coming in starts at its frequency
            self._freq_from[silent] = freqs[silent]
            self._ramp_pos = 0
            self._applied = sequence
        fade_sequence, direction = self._fade_request
        if fade_sequence != self._fade_applied:
            self._gain_dir = direction
            self._fade_applied = fade_sequence

    def _render(self, out: np.ndarray) -> None:
        self._take_requests()
        b = out.shape[0]
        freq, amp, r = self._freq[:b], self._amp[:b], self._r[:b]
        if self._ramp_pos < self._ramp_frames:
            np.add(self._k[:b], self._ramp_pos, out=r)
            np.multiply(r, 1.0 / self._ramp_frames, out=r)
            np.minimum(r, 1.0, out=r)
            np.subtract(self._freq_to, self._freq_from, out=freq[0])
            np.multiply(r, freq[0], out=freq)
            np.add(freq, self._freq_from, out=freq)
            np.subtract(self._amp_to, self._amp_from, out=amp[0])
            np.multiply(r, amp[0], out=amp)
            np.add(amp, self._amp_from, out=amp)
            self._ramp_pos = min(self._ramp_pos + b, self._ramp_frames)
        else:
            freq[:] = self._freq_to
            amp[:] = self._amp_to
        # phase accumulators: φ[k] = φ₀ + 2π/fs · Σ_{m≤k} f[m]
        np.cumsum(freq, axis=0, out=freq)
        np.multiply(freq, 2 * math.pi / self.samplerate, out=freq)
        np.add(freq, self._phase, out=freq)
        np.remainder(freq[b - 1], 2 * math.pi, out=self._phase)
        np.sin(freq, out=freq)
        np.multiply(freq, amp, out=freq)
        total = self._sum[:b]
        np.matmul(freq, self._select, out=total)
        # fade
        if self._gain_dir != 0 or self._gain < 1.0:
            fade = self._fade[:b]
            np.multiply(self._k[:b], self._fade_step * self._gain_dir, out=fade)
            np.add(fade, self._gain, out=fade)
            np.clip(fade, 0.0, 1.0, out=fade)
            self._gain = float(fade[b - 1, 0])
            if self._gain in (0.0, 1.0):
                self._gain_dir = 0
            np.multiply(total, fade, out=total)
        out[:] = total


def render_offline(engine: MultisineEngine, frames: int, *, blocksize: int = 256,
                   events: Sequence[tuple[int, Callable[[], None]]] = ()) -> np.ndarray:
    """Render ``frames`` frames through the engine's callback in blocks of ``blocksize``.

    ``events`` are (frame, action) pairs; each action runs before the block that contains its
    frame (that is how a live parameter change is applied in a render). Returns a float32
    array (frames, channels).
    """
    if frames < 0 or blocksize < 1:
        raise ValueError(f"frames must be >= 0 and blocksize >= 1, got {frames!r}, {blocksize!r}")
    out = np.zeros((frames, engine.channels), dtype=np.float32)
    pending = sorted(events, key=lambda e: e[0])
    position = 0
    while position < frames:
        while pending and pending[0][0] < position + blocksize:
            pending.pop(0)[1]()
        stop = min(frames, position + blocksize)
        engine(out[position:stop])
        position = stop
    return out


def benchmark(*, seconds: float = 1.0, blocksize: int = 256, terms: int = 5,
              samplerate: int = 48000, repeats: int = 5) -> dict[str, float]:
    """CPU time to render ``seconds`` of stereo audio in ``blocksize`` blocks (best of repeats).

    Each repeat runs the real callback code on a preallocated float32 block, with a parameter
    change (and so a ramp) every 100 ms and a fade in at the start.
    """
    engine = MultisineEngine(samplerate)
    rng = np.random.default_rng(0)
    freqs = rng.uniform(150, 300, (2, terms))
    engine.reset(freqs, np.full((2, terms), 0.1), rng.uniform(0, 2 * np.pi, (2, terms)))
    engine.fade_in()
    block = np.zeros((blocksize, 2), dtype=np.float32)
    blocks = int(math.ceil(seconds * samplerate / blocksize))
    change_every = max(int(0.1 * samplerate / blocksize), 1)
    best = math.inf
    for _ in range(repeats):
        start = time.process_time()
        for i in range(blocks):
            if i % change_every == 0:
                engine.set_terms(freqs, np.full((2, terms), 0.1 + 0.05 * ((i // change_every) % 2)))
            engine(block)
        best = min(best, time.process_time() - start)
    return {"cpu_ms_per_s": 1000.0 * best / seconds, "blocksize": blocksize,
            "samplerate": samplerate, "terms_per_channel": terms, "blocks": blocks}
