"""Colorimetry of the BRRDF previews: illuminants on the bispectral bands, CIE 1931, sRGB, ΔE2000.

Everything rests on colour-science (CMFs, illuminant tables, XYZ → sRGB, CIELAB, ΔE2000);
this module only puts its spectra on the studio's bands. A grid wavelength is the centre of a
band reaching half-way to its neighbours (20 nm bands on the default grid). Consistent with the
radiance-factor convention of the bispectral BRRDF (output in band λ_o = Σ_i f̃(λ_o, λ_i) ×
input in band λ_i):

- an illuminant becomes its *band-integrated* energy per band, E_b = ∫_band S(λ) dλ;
- a colour-matching function becomes its *band mean*, x̄_b = (1/Δ_b) ∫_band x̄(λ) dλ, so that
  Σ_b L_b x̄_b ≈ ∫ L(λ) x̄(λ) dλ for band-integrated radiances L_b.

Tristimulus values of a preview are relative to the illuminant's white: the XYZ of a perfect
white Lambertian reflector lit at normal incidence, on the same bands, has Y = 1. CIELAB (and so
ΔE2000) uses that white as its reference, whatever the illuminant — also for the violet LED.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

import colour
import numpy as np

from processing.brrdf import optics
from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import band_edges

#: The CIE 1931 2° standard observer: the colour-matching functions of every preview.
OBSERVER = "CIE 1931 2 Degree Standard Observer"
#: The tabulated CIE illuminants the studio offers by name (colour-science's keys).
TABULATED_ILLUMINANTS = {"D65": "D65", "A": "A", "F11": "FL11"}
#: FWHM limits of a narrow UV/violet LED (InGaN datasheets quote 9–15 nm; seed §4.4.1 uses
#: 370–420 nm LEDs): within 370–420 nm the width is the virtual goniometer's
#: (`processing.brrdf.optics.led_fwhm_nm`: 10 nm at 370 nm to 15 nm at 420 nm), held at the
#: nearer limit outside.
LED_FWHM_RANGE_NM = (10.0, 15.0)
#: Blackbody temperatures accepted by name (``blackbody:5600``).
BLACKBODY_RANGE_K = (500.0, 100_000.0)
#: LED peaks accepted by name (``led:400``): near UV to the end of the visible.
LED_RANGE_NM = (250.0, 830.0)
ILLUMINANT_HELP = "D65, A, F11, blackbody:KELVIN (e.g. blackbody:5600) or led:NM (e.g. led:400)"


@dataclass(frozen=True, eq=False)
class Illuminant:
    """A light source by name with its relative spectral power distribution.

    ``wavelengths_nm`` and ``power`` tabulate S(λ) (relative units per nm); outside the table
    the source emits nothing.
    """

    name: str
    wavelengths_nm: np.ndarray
    power: np.ndarray

    def band_energy(self, band_centres_nm) -> np.ndarray:
        """Band-integrated energy ∫_band S(λ) dλ of each band (relative units)."""
        return band_integrals(self.wavelengths_nm, self.power, band_centres_nm)


def illuminant(name: str) -> Illuminant:
    """The illuminant called ``name``: D65, A, F11, ``blackbody:5600`` or ``led:400``.

    Parameters
    ----------
    name : str
        A tabulated CIE illuminant (D65, A, F11), a Planckian radiator ``blackbody:KELVIN`` or a
        narrow LED ``led:PEAK_NM`` (Gaussian, the width of `led_fwhm_nm`).

    Raises
    ------
    BrrdfError
        An unknown name or a temperature/peak out of range (one line naming the value).
    """
    text = str(name).strip()
    key = text.upper()
    if key in TABULATED_ILLUMINANTS:
        sd = colour.SDS_ILLUMINANTS[TABULATED_ILLUMINANTS[key]]
        return Illuminant(key, np.asarray(sd.wavelengths, float), np.asarray(sd.values, float))
    match = re.fullmatch(r"(blackbody|led):\s*([0-9.eE+-]+)\s*(k|nm)?", text, re.IGNORECASE)
    if match is None:
        raise BrrdfError(f"illuminant {text!r}: unknown; expected {ILLUMINANT_HELP}")
    kind, number, unit = match.group(1).lower(), match.group(2), (match.group(3) or "").lower()
    if unit and unit != {"blackbody": "k", "led": "nm"}[kind]:
        raise BrrdfError(f"illuminant {text!r}: a {kind} takes "
                         f"{'kelvin' if kind == 'blackbody' else 'nm'}, not {unit!r}")
    try:
        value = float(number)
    except ValueError:
        raise BrrdfError(f"illuminant {text!r}: {number!r} is not a number") from None
    if kind == "blackbody":
        low, high = BLACKBODY_RANGE_K
        if not (math.isfinite(value) and low <= value <= high):
            raise BrrdfError(f"illuminant {text!r}: temperature must be {low:g} … {high:g} K")
        shape = colour.SpectralShape(300, 830, 1)
        sd = colour.sd_blackbody(value, shape)
        return Illuminant(f"blackbody:{value:g}", np.asarray(sd.wavelengths, float),
                          np.asarray(sd.values, float) / np.max(sd.values))
    low, high = LED_RANGE_NM
    if not (math.isfinite(value) and low <= value <= high):
        raise BrrdfError(f"illuminant {text!r}: LED peak must be {low:g} … {high:g} nm")
    return led(value)


def led_fwhm_nm(peak_nm: float) -> float:
    """FWHM of an LED peaking at ``peak_nm``: the goniometer's LED model, within 10–15 nm."""
    low, high = LED_FWHM_RANGE_NM
    return float(min(max(optics.led_fwhm_nm(peak_nm), low), high))


def led(peak_nm: float, fwhm_nm: float | None = None) -> Illuminant:
    """A narrow-band LED: a Gaussian of ``fwhm_nm`` (default `led_fwhm_nm`) FWHM, peak 1."""
    fwhm_nm = led_fwhm_nm(peak_nm) if fwhm_nm is None else fwhm_nm
    if not (math.isfinite(fwhm_nm) and fwhm_nm > 0):
        raise BrrdfError(f"LED fwhm_nm must be a positive number, got {fwhm_nm!r}")
    reach = 4.0 * fwhm_nm        # the Gaussian is < 1e-19 beyond ±4 FWHM
    shape = colour.SpectralShape(math.floor(peak_nm - reach), math.ceil(peak_nm + reach), 0.5)
    sd = colour.sd_gaussian(peak_nm, fwhm_nm, shape, method="FWHM")
    return Illuminant(f"led:{peak_nm:g}", np.asarray(sd.wavelengths, float),
                      np.asarray(sd.values, float))


def band_integrals(wavelengths_nm, values, band_centres_nm) -> np.ndarray:
    """∫_band v(λ) dλ per band of a tabulated function (linear between its samples, zero
    outside its table), exactly.

    ``values`` may carry trailing axes (e.g. the three CMFs, (n, 3)).
    """
    wl = np.asarray(wavelengths_nm, dtype=float)
    v = np.asarray(values, dtype=float)
    columns = v.reshape(len(wl), -1)
    edges = band_edges(band_centres_nm)
    # The antiderivative of the piecewise-linear function at the band edges.
    x = np.clip(edges, wl[0], wl[-1])
    cumulative = np.concatenate([np.zeros((1, columns.shape[1])),
                                 np.cumsum(0.5 * (columns[1:] + columns[:-1])
                                           * np.diff(wl)[:, None], axis=0)])
    j = np.clip(np.searchsorted(wl, x, side="right") - 1, 0, len(wl) - 2)
    t = (x - wl[j])[:, None]
    slope = (columns[j + 1] - columns[j]) / (wl[j + 1] - wl[j])[:, None]
    at_edges = cumulative[j] + t * (columns[j] + 0.5 * slope * t)
    result = np.diff(at_edges, axis=0)
    return result.reshape((len(edges) - 1,) + v.shape[1:])


@lru_cache(maxsize=8)
def _cmf_table() -> tuple[np.ndarray, np.ndarray]:
    cmfs = colour.MSDS_CMFS[OBSERVER]
    return np.asarray(cmfs.wavelengths, float), np.asarray(cmfs.values, float)


def xyz_cmfs(band_centres_nm) -> np.ndarray:
    """CIE 1931 2° x̄, ȳ, z̄ as band means on the bands centred on ``band_centres_nm`` (n, 3)."""
    wavelengths, values = _cmf_table()
    integrals = band_integrals(wavelengths, values, band_centres_nm)
    return integrals / np.diff(band_edges(band_centres_nm))[:, None]


#: Linear sRGB (IEC 61966-2-1, D65 white) from CIE XYZ, and its exact inverse (colour-science's
#: two published matrices are rounded apart by 4·10⁻⁵; a round trip here is exact, so an RGB
#: engine returning its input colour renders the very XYZ it was given).
XYZ_TO_LINEAR_SRGB = np.asarray(colour.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB, float)
LINEAR_SRGB_TO_XYZ = np.linalg.inv(XYZ_TO_LINEAR_SRGB)


def srgb_cmfs(band_centres_nm) -> np.ndarray:
    """The linear-sRGB colour-matching functions r̄, ḡ, b̄ (band means, (n, 3)).

    r̄ḡb̄ = M_XYZ→sRGB · x̄ȳz̄: integrating a spectrum against them gives its linear sRGB
    (with negative lobes — the spectral locus lies outside the sRGB gamut).
    """
    return xyz_cmfs(band_centres_nm) @ XYZ_TO_LINEAR_SRGB.T


#: Where the UV band of an RGBU engine ends (nm): ū(λ) = ((cutoff − λ) / 250 nm)² below it.
UV_BAND_CUTOFF_NM = 550.0
_UV_BAND_SCALE_NM = 250.0


def uv_band(band_centres_nm) -> np.ndarray:
    """The UV channel ū of an RGBU engine (band means, (n,)), after Fichet, Belcour and Barla
    (CGF 2024): a weight that is largest in the near UV and fades out quadratically across the
    blue to zero at `UV_BAND_CUTOFF_NM`. It carries the light the CMFs barely see (a 400 nm LED)
    so that the reduced reradiation matrix knows where it excites; its scale is immaterial
    (the reduction is invariant to any change of basis)."""
    edges = band_edges(band_centres_nm)
    cutoff = UV_BAND_CUTOFF_NM
    low, high = np.minimum(edges[:-1], cutoff), np.minimum(edges[1:], cutoff)
    # The band mean of the quadratic, integrated in closed form.
    integral = ((cutoff - low) ** 3 - (cutoff - high) ** 3) / (3.0 * _UV_BAND_SCALE_NM ** 2)
    return integral / np.diff(edges)


def xyz_to_linear_srgb(xyz) -> np.ndarray:
    """Linear sRGB of CIE XYZ (Y = 1 is full scale); no clipping, no adaptation."""
    return colour.XYZ_to_RGB(np.asarray(xyz, float), "sRGB", illuminant=None,
                             chromatic_adaptation_transform=None, apply_cctf_encoding=False)


def linear_srgb_to_xyz(rgb) -> np.ndarray:
    """CIE XYZ of linear sRGB values (the exact inverse of `xyz_to_linear_srgb`)."""
    return np.asarray(rgb, float) @ LINEAR_SRGB_TO_XYZ.T


def encode_srgb(linear_rgb) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1) of linear values clipped to [0, 1]."""
    return colour.models.eotf_inverse_sRGB(np.clip(np.asarray(linear_rgb, float), 0.0, 1.0))


def white_point_xy(white_xyz) -> np.ndarray:
    """CIE xy chromaticity of a white's XYZ (the CIELAB reference)."""
    white = np.asarray(white_xyz, dtype=float)
    if white.shape != (3,) or not np.all(np.isfinite(white)) or not white.sum() > 0:
        raise BrrdfError(f"white_xyz must be 3 finite values with a positive sum, got {white!r}")
    return colour.XYZ_to_xy(white)


def xyz_to_lab(xyz, white_xyz) -> np.ndarray:
    """CIELAB of XYZ relative to ``white_xyz``; ``xyz`` is scaled so the white has Y = 1."""
    white = np.asarray(white_xyz, dtype=float)
    xy = white_point_xy(white)
    return colour.XYZ_to_Lab(np.asarray(xyz, float) / white[1], illuminant=xy)


def delta_e2000(xyz_a, xyz_b, white_xyz) -> np.ndarray:
    """CIE ΔE2000 between two sets of XYZ (same shape (…, 3)) through CIELAB of ``white_xyz``."""
    return np.asarray(colour.delta_E(xyz_to_lab(xyz_a, white_xyz), xyz_to_lab(xyz_b, white_xyz),
                                     method="CIE 2000"), dtype=float)
