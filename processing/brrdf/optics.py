"""The goniometer's spectral chain (seed §4.4.1–4.4.2): filters, light sources, camera QE.

Everything is sampled on one fine wavelength grid, `WAVELENGTHS_NM` (300–780 nm, 2 nm), fine
enough to resolve a 10 nm pass band. The chain of one capture — camera filter tuned to λ_o,
light filter tuned to λ_i, one light source on — is summed up by `capture_weights`:

    electrons/s = K · Σ_λ Σ_λ' w_cam(λ) · A(λ, λ') · w_light(λ') · (angular factor) · cos θ_i

with A the material's reradiation (Donaldson) matrix on the fine grid (radiance-factor
convention, band-integrated over each 2 nm excitation bin) and K the radiance scale of the
virtual goniometer (`processing.brrdf.simulation`). The same weights are the "nominal chain"
of the spectral calibration (seed §4.4.2: the transmission curves of the illumination and
detection branch), so the simulator and the calibration can never disagree about them.

The numbers, and where they come from (each one a documented approximation, not a
measurement of a particular unit):

- **Tunable filters** (`LctfModel`, CRi VariSpec VIS-like, seed §4.4.1: "transmission bands
  about 10 nm–20 nm wide, 400 nm to 720 nm"). Pass band: the profile of an ideal many-stage
  Lyot filter, sinc²(0.886 Δλ / FWHM) (the product of the stages' cos² transmissions tends to
  it). FWHM: the VIS-10's nominal 10 nm up to 550 nm, widening as λ² above it (a Lyot
  filter's band is constant in wavenumber): 11.9 nm at 600, 14.0 at 650, 17.1 nm at 720 nm.
  (The real filter also narrows as λ² in the blue, which would only cost light; 10 nm is the
  seed's lower bound.) Crosstalk: the side lobes of the Lyot profile by their mean
  envelope 1/(2π²u²) (neither real filters nor the spectrometers that measure them show the
  ideal nulls between the lobes; u = 1 is the first zero), scaled by ``side_lobe_scale`` =
  0.3 and falling as u⁻⁴ beyond the third lobe (u > 3: stage errors and the blocking glass
  end the ideal u⁻² tail) — assumptions giving 0.5 % (400–500 nm) to 1.5 % (720 nm) of the
  peak at the neighbouring band 20 nm away, 0.1–0.3 % at 40 nm — plus a flat out-of-band
  leakage of 10⁻⁴ of the polariser transmission (LCTF blocking of OD 4, assumed). With both
  filters, a white reflector seen at λ_o = λ_i + 20 nm gives 1–2 % of its diagonal signal up
  to 600 nm, 4 % at 650 and 11 % at 720 nm (the pass bands overlap there) — the "slight
  crosstalk between neighboring filter bands" of seed §4.4.2. Peak
  transmission: a logistic curve, 11 % at 400 nm, 24 % at 450, 38 % at 500, 49 % at 560, 54 %
  at 650, 55 % at 720 nm — the shape of VariSpec VIS transmission curves for unpolarised light
  (the entrance polariser alone takes half; the blue is lost in the liquid-crystal stages).
- **Xenon source** (XION Xenon R180 through a light guide): a 6000 K blackbody (xenon short
  arcs have a correlated colour temperature of 5500–6000 K and a nearly flat visible spectrum;
  the emission lines above 800 nm are outside the grid) times a logistic UV fall-off, 50 % at
  410 nm and 12 nm wide, standing for the light guide's glass and the UV blocking of medical
  sources. Relative spectral irradiance, 1 per nm at 560 nm. It lights the sample through the
  light filter.
- **UV LEDs** 370–420 nm in 10 nm steps (seed §4.4.1): Gaussian spectra whose FWHM rises from
  10 nm (370 nm) to 15 nm (420 nm), as InGaN UV LED datasheets quote 9–15 nm. Each is
  normalised to the integrated irradiance `LED_INTEGRATED_IRRADIANCE` = 10 (in units of the
  xenon's spectral irradiance at 560 nm × 1 nm): a little more than the xenon delivers
  through the light filter at 600 nm (8.5), and 8–24× the filtered xenon at 420–400 nm —
  why the seed added them. The LEDs light the sample directly (the wheel sits beside the
  xenon light guide, seed Fig. 4.4), not through the light filter: for an LED capture the
  light filter setting does not matter.
- **Camera QE**: a typical monochrome interline CCD with microlenses (the class of the
  ProgRes MFcool's sensor): peak 0.62 at 500 nm, 0.42 at 400, 0.54 at 600, 0.36 at 700 nm,
  0.22 at 780 nm, 0.05 at 300 nm (PCHIP through these points).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.interpolate import PchipInterpolator

from processing.brrdf.errors import BrrdfError
from processing.numbers import finite_number

#: The fine wavelength grid of the spectral chain (nm).
STEP_NM = 2.0
WAVELENGTHS_NM = np.arange(300.0, 780.0 + STEP_NM / 2, STEP_NM)
WAVELENGTHS_NM.setflags(write=False)

#: Where the relative spectra are normalised (nm).
REFERENCE_NM = 560.0

#: FWHM of sinc²(u) (u in units where the first zeros are at ±1).
_SINC2_FWHM = 0.885892941378904


@dataclass(frozen=True)
class LctfModel:
    """Transmission of a liquid-crystal tunable filter (Lyot type) tuned to a wavelength.

    Parameters
    ----------
    min_nm, max_nm
        Tuning range.
    fwhm_min_nm, fwhm_reference_nm
        Pass-band FWHM: ``fwhm_min_nm · max(1, (λ / fwhm_reference_nm)²)``.
    peak_max, peak_half_nm, peak_width_nm
        Peak transmission ``peak_max / (1 + exp(−(λ − peak_half_nm) / peak_width_nm))``.
    side_lobe_scale
        Side lobes of the ideal Lyot profile sinc² are multiplied by this (crosstalk).
    wing_knee
        Beyond this many first-zero distances (u) the side lobes fall as u⁻⁴, not u⁻².
    leakage
        Out-of-band transmission, relative to the peak transmission at that wavelength.
    """

    name: str = "VariSpec VIS-like LCTF"
    min_nm: float = 400.0
    max_nm: float = 720.0
    fwhm_min_nm: float = 10.0
    fwhm_reference_nm: float = 550.0
    peak_max: float = 0.55
    peak_half_nm: float = 463.3
    peak_width_nm: float = 45.65
    side_lobe_scale: float = 0.3
    wing_knee: float = 3.0
    leakage: float = 1e-4

    def fwhm_nm(self, centre_nm: float) -> float:
        """Pass-band FWHM (nm) when tuned to ``centre_nm``."""
        return self.fwhm_min_nm * max(1.0, (float(centre_nm) / self.fwhm_reference_nm) ** 2)

    def peak_transmission(self, wavelength_nm: np.ndarray | float) -> np.ndarray:
        """Peak transmission of a band centred at ``wavelength_nm`` (0 … ``peak_max``)."""
        x = (np.asarray(wavelength_nm, dtype=np.float64) - self.peak_half_nm) / self.peak_width_nm
        return self.peak_max / (1.0 + np.exp(-x))

    def transmission(self, centre_nm: float, wavelengths_nm: np.ndarray = WAVELENGTHS_NM
                     ) -> np.ndarray:
        """Transmission at ``wavelengths_nm`` of the filter tuned to ``centre_nm``.

        Raises
        ------
        BrrdfError
            ``centre_nm`` outside the tuning range.
        """
        centre = _finite("centre_nm", centre_nm)
        if not self.min_nm - 1e-9 <= centre <= self.max_nm + 1e-9:
            raise BrrdfError(f"{self.name}: centre_nm {centre_nm!r} is outside the tuning range "
                             f"{self.min_nm:g} … {self.max_nm:g} nm")
        wavelengths = np.asarray(wavelengths_nm, dtype=np.float64)
        u = _SINC2_FWHM * (wavelengths - centre) / self.fwhm_nm(centre)
        main = np.where(np.abs(u) < 1.0, np.sinc(u) ** 2, 0.0)
        # The side lobes by their mean envelope 1/(2π²u²): neither real filters nor the
        # spectrometers that measure them show the ideal profile's nulls.
        u2 = np.maximum(u * u, 1e-12)
        knee2 = self.wing_knee ** 2
        wings = self.side_lobe_scale / (2.0 * np.pi ** 2 * u2) * np.where(
            u2 > knee2, knee2 / u2, 1.0)
        lobes = np.where(np.abs(u) < 0.5, main, np.maximum(main, wings))
        polariser = self.peak_transmission(wavelengths)
        return (self.peak_transmission(centre) * lobes
                + self.leakage * polariser * (1.0 - lobes))


#: The light and camera filters of the virtual goniometer (both VariSpec VIS-like).
LIGHT_LCTF = LctfModel(name="light filter")
CAMERA_LCTF = LctfModel(name="camera filter")


def light_filter(wavelength_nm: float, *, model: LctfModel = LIGHT_LCTF) -> np.ndarray:
    """Transmission on `WAVELENGTHS_NM` of the light filter tuned to λ_i = ``wavelength_nm``."""
    return model.transmission(wavelength_nm)


def camera_filter(wavelength_nm: float, *, model: LctfModel = CAMERA_LCTF) -> np.ndarray:
    """Transmission on `WAVELENGTHS_NM` of the camera filter tuned to λ_o = ``wavelength_nm``."""
    return model.transmission(wavelength_nm)


# -- light sources ----------------------------------------------------------------------------
XENON = "xenon"
XENON_TEMPERATURE_K = 6000.0
XENON_UV_HALF_NM = 410.0
XENON_UV_WIDTH_NM = 12.0

LED_CENTRES_NM = (370, 380, 390, 400, 410, 420)
LED_INTEGRATED_IRRADIANCE = 10.0
LED_PREFIX = "uv-led-"

#: Every source the virtual goniometer has: the xenon lamp, then the UV LEDs by wavelength.
SOURCES = (XENON, *(f"{LED_PREFIX}{c}" for c in LED_CENTRES_NM))
#: Sources that light the sample through the light filter.
FILTERED_SOURCES = frozenset({XENON})


def led_name(centre_nm: float) -> str:
    """The source name of the UV LED centred at ``centre_nm`` (``uv-led-400``)."""
    return f"{LED_PREFIX}{int(round(centre_nm))}"


def led_fwhm_nm(centre_nm: float) -> float:
    """FWHM of a UV LED's spectrum: 10 nm at 370 nm rising to 15 nm at 420 nm."""
    return 10.0 + (float(centre_nm) - 370.0) / 10.0


def _planck(wavelength_nm: np.ndarray, temperature_k: float) -> np.ndarray:
    c2 = 1.438776877e7                  # second radiation constant, nm·K
    lam = np.asarray(wavelength_nm, dtype=np.float64)
    return lam ** -5 / np.expm1(c2 / (lam * temperature_k))


def _xenon(wavelengths_nm: np.ndarray) -> np.ndarray:
    def raw(lam):
        cut = 1.0 / (1.0 + np.exp(-(np.asarray(lam, float) - XENON_UV_HALF_NM) / XENON_UV_WIDTH_NM))
        return _planck(lam, XENON_TEMPERATURE_K) * cut
    return raw(wavelengths_nm) / raw(np.array([REFERENCE_NM]))[0]


def _led(centre_nm: float, wavelengths_nm: np.ndarray) -> np.ndarray:
    sigma = led_fwhm_nm(centre_nm) / (2.0 * math.sqrt(2.0 * math.log(2.0)))
    shape = np.exp(-0.5 * ((wavelengths_nm - centre_nm) / sigma) ** 2)
    return LED_INTEGRATED_IRRADIANCE * shape / (shape.sum() * STEP_NM)


@lru_cache(maxsize=None)
def _source_cached(name: str) -> np.ndarray:
    if name == XENON:
        spectrum = _xenon(WAVELENGTHS_NM)
    elif name.startswith(LED_PREFIX) and name[len(LED_PREFIX):].isdigit() \
            and int(name[len(LED_PREFIX):]) in LED_CENTRES_NM:
        spectrum = _led(float(name[len(LED_PREFIX):]), WAVELENGTHS_NM)
    else:
        raise BrrdfError(f"source {name!r} is not a light source of the goniometer; "
                         f"known: {', '.join(SOURCES)}")
    spectrum.setflags(write=False)
    return spectrum


def source_spectrum(name: str) -> np.ndarray:
    """Relative spectral irradiance (per nm) of source ``name`` on `WAVELENGTHS_NM`.

    ``xenon`` is 1 at 560 nm; each ``uv-led-<nm>`` integrates (Σ S·Δλ) to
    `LED_INTEGRATED_IRRADIANCE`. The returned array is read-only.

    Raises
    ------
    BrrdfError
        An unknown source name.
    """
    return _source_cached(str(name))


def default_source(excitation_nm: float, *, light_model: LctfModel = LIGHT_LCTF) -> str:
    """The source that excites at λ_i: the UV LED centred there, else the filtered xenon.

    The LEDs (370–420 nm) are far brighter in the near UV and blue than the filtered xenon
    (seed §4.4.1), so every λ_i an LED covers is taken with it.

    Raises
    ------
    BrrdfError
        No LED is centred at λ_i and the light filter cannot tune to it.
    """
    wavelength = _finite("excitation_nm", excitation_nm)
    centre = int(round(wavelength))
    if abs(centre - wavelength) < 1e-6 and centre in LED_CENTRES_NM:
        return led_name(centre)
    if light_model.min_nm - 1e-9 <= wavelength <= light_model.max_nm + 1e-9:
        return XENON
    raise BrrdfError(f"no source of the goniometer excites at {excitation_nm!r} nm: the UV LEDs "
                     f"are at {', '.join(map(str, LED_CENTRES_NM))} nm and the light filter "
                     f"tunes {light_model.min_nm:g} … {light_model.max_nm:g} nm")


# -- camera ------------------------------------------------------------------------------------
_QE_POINTS = ((300, 0.05), (350, 0.25), (400, 0.42), (450, 0.57), (500, 0.62), (550, 0.60),
              (600, 0.54), (650, 0.45), (700, 0.36), (750, 0.27), (780, 0.22))


@lru_cache(maxsize=1)
def _qe_cached() -> np.ndarray:
    nm, qe = np.array(_QE_POINTS, dtype=np.float64).T
    curve = PchipInterpolator(nm, qe)(WAVELENGTHS_NM)
    curve.setflags(write=False)
    return curve


def camera_qe() -> np.ndarray:
    """Quantum efficiency (electrons per photon) of the camera on `WAVELENGTHS_NM` (read-only)."""
    return _qe_cached()


# -- the chain of one capture -----------------------------------------------------------------
def capture_weights(emission_nm: float | None, excitation_nm: float | None, source: str | None, *,
                    light_model: LctfModel = LIGHT_LCTF, camera_model: LctfModel = CAMERA_LCTF
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The detection and illumination weights of a capture on `WAVELENGTHS_NM`.

    Parameters
    ----------
    emission_nm
        λ_o, the camera filter's wavelength (None: no camera filter in front of the lens).
    excitation_nm
        λ_i, the light filter's wavelength (used only for a source behind the light filter,
        `FILTERED_SOURCES`; None means no light filter in the beam).
    source
        The source switched on (`SOURCES`), or None (all off: the illumination is zero).

    Returns
    -------
    w_cam, w_light
        ``w_cam(λ) = T_cam(λ; λ_o) · QE(λ) · (λ / 560 nm) · Δλ`` — the camera's response to a
        spectral radiance density, photons counted (λ/hc, relative to 560 nm) and summed over
        the 2 nm bins; ``w_light(λ') = T_light(λ'; λ_i) · S(λ')`` — the relative spectral
        irradiance at the sample. A perfect white Lambertian reflector facing the light gives
        ``Σ w_cam · w_light`` (times the radiance scale K and the exposure).

    Raises
    ------
    BrrdfError
        A wavelength outside its filter's range, or an unknown source.
    """
    w_cam = camera_qe() * (WAVELENGTHS_NM / REFERENCE_NM) * STEP_NM
    if emission_nm is not None:
        w_cam = w_cam * camera_model.transmission(emission_nm)
    if source is None:
        return w_cam, np.zeros_like(WAVELENGTHS_NM)
    spectrum = source_spectrum(source)
    if source in FILTERED_SOURCES and excitation_nm is not None:
        return w_cam, light_model.transmission(excitation_nm) * spectrum
    return w_cam, np.array(spectrum)


def white_response(emission_nm: float | None, excitation_nm: float | None, source: str | None,
                   **models: LctfModel) -> float:
    """``Σ w_cam · w_light``: the relative signal of a perfect white Lambertian reflector
    (f̃ = 1, wavelength-preserving) lit and seen head-on in this capture."""
    w_cam, w_light = capture_weights(emission_nm, excitation_nm, source, **models)
    return float(np.dot(w_cam, w_light))


def _finite(name: str, value: float) -> float:
    return finite_number(name, value, BrrdfError)
