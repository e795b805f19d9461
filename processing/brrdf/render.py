"""Rendering previews of a bispectral BRRDF: the sample sphere under an illuminant, five ways.

A preview answers seed §4.6.2's question — how much of a fluorescent material's appearance
survives a coarser representation? — for one illuminant. Each representation is reduced from
the same bispectral sample D (the (n_o, n_i) Donaldson matrix of radiance factors, emission ×
excitation, of a `BispectralGrid`) and rendered the way an engine of its kind would:

``bispectral``
    The full matrix: out(λ_o) = Σ_i D(λ_o, λ_i) E(λ_i) (the bispectral rendering equation 4.1
    in the radiance-factor convention, E the band-integrated irradiance).
``spectral``
    A spectral BRDF (seed §4.6.2: "assuming a uniform illuminant spectrum"): the reflectance
    ρ(λ_o) = Σ_i D(λ_o, λ_i) (row sums — what the material returns in band λ_o under equal
    energy in every band), rendered as out(λ_o) = ρ(λ_o) E(λ_o).
``rgbxrgb``
    The seed's RGB×RGB: D integrated over the colour-matching curves into a 3×3 matrix,
    M = A (Xₒᵀ D Xᵢ N⁻¹) A⁻¹, where Xₒ (n_o × 3) and Xᵢ (n_i × 3) hold the CIE 1931 x̄ȳz̄
    (band means, `colour.xyz_cmfs`) on the emission and excitation bands, N = diag(Σ_λ Xᵢ)
    makes each input curve a unit spectrum — an input channel stands for the spectrum of its
    own curve — and A = M_XYZ→sRGB takes the matrix to linear-sRGB primaries. This is the
    "naive" reduction Fichet, Belcour and Barla compare against; the curves are the
    non-negative CIE ones, since a normalised curve must be a spectrum (r̄ḡb̄ have negative
    lobes).
``rgbxrgb-reduced``
    The non-orthogonal reduction of Fichet, Belcour and Barla (CGF 2024, "Non-orthogonal
    reduction for rendering fluorescent materials in non-spectral engines"), the issue's
    (TᵀT)⁻¹Tᵀ F T: T = Tᵢ, the colour-matching matrix on the excitation bands — the columns
    r̄ḡb̄ (linear-sRGB CMFs, `colour.srgb_cmfs`) and, as in their paper, a UV band ū
    (`colour.uv_band`) for light the CMFs barely see — and F = Dᵀ, their reradiation matrix,
    indexed [excitation, emission] and multiplying row vectors (rgb_out = rgb_in · M). In this
    module's column convention M = Tₒᵀ D Tᵢ (TᵢᵀTᵢ)⁻¹ = Tₒᵀ D (Tᵢᵀ)⁺, Tₒ the same curves on
    the emission bands: an input colour is upsampled to the minimum-norm spectrum that has it,
    (Tᵢᵀ)⁺ c, the matrix applied, and the result integrated against the curves. Because
    Tᵢᵀ(Tᵢᵀ)⁺ = I it is exact for every input spectrum in the span of the curves, a
    wavelength-preserving grey (D = ρ·I on shared axes) gives M = ρ·I whatever the light, and
    the result does not depend on the primaries (T → T·B gives B⁻¹MB). The lights of such an
    engine carry a fourth (U) value, Tᵢᵀ E; ``uv_band=False`` gives the plain 3×3 (which
    cannot place a 400 nm LED's light and loses to ``rgbxrgb`` under it on all four measured
    materials).
``rgb``
    An RGB BRDF: the spectral reflectance reduced to linear sRGB under a uniform spectrum,
    ρ_c = Σ_o r̄_c(λ_o) ρ(λ_o) / Σ_o r̄_c(λ_o), rendered as out_c = ρ_c · E_c.

The RGB engines light with the illuminant's linear sRGB E_c = Σ_i r̄_c(λ_i) E(λ_i) (and its U
value for the reduced matrix); their output RGB becomes XYZ through the sRGB primaries. All XYZ
are relative to the illuminant's white (a perfect white Lambertian reflector at normal
incidence has Y = 1, `processing.brrdf.colour`), so ΔE2000 to the bispectral rendering compares
like with like.

Materials: a `BrrdfTable` (looked up per pixel), a `ReradiationMatrix` (resampled onto the
default grid, with a Lambertian angular model — the BFC files), or anything with
``evaluate(theta_o, theta_i, phi_d, grid)`` (the virtual goniometer's `GonioMaterial`).
The sphere and its per-pixel angles come from `processing.brrdf.geometry`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from processing.brrdf import colour
from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import sphere_angles
from processing.brrdf.grid import TOLERANCE_NM, BispectralGrid, default_grid
from processing.brrdf.reradiation import ReradiationMatrix, resample
from processing.io.atomic import WriteError, atomic_path

BISPECTRAL = "bispectral"
SPECTRAL = "spectral"
RGBXRGB = "rgbxrgb"
RGBXRGB_REDUCED = "rgbxrgb-reduced"
RGB = "rgb"
#: The representations a preview can use, fullest first.
REPRESENTATIONS = (BISPECTRAL, SPECTRAL, RGBXRGB, RGBXRGB_REDUCED, RGB)
#: The illuminants of the tab's previews (seed Figs. 4.13–4.16): daylight, the 5600 K of the
#: seed's photographs, the 400 nm UV LED.
PREVIEW_ILLUMINANTS = ("D65", "blackbody:5600", "led:400")
#: The wavelengths a grid must cover on both axes to be rendered (nm): outside them the CIE
#: 1931 CMFs hold < 0.1 % of their weight, inside they cannot be left out.
VISIBLE_RANGE_NM = (400.0, 700.0)
#: The default view: the turntable angle between light and camera, and the image size.
DEFAULT_BETA_RAD = math.radians(45.0)
DEFAULT_RESOLUTION = (256, 256)
#: Room around the sphere's silhouette in a preview (`geometry.sphere_angles`' ``margin``).
DEFAULT_MARGIN = 0.1


# -- reductions (illuminant-free) ------------------------------------------------------------------
def _pair_values(values: Any, grid: BispectralGrid) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != grid.n_pairs:
        raise BrrdfError(f"`values` must have {grid.n_pairs} pair values on its last axis "
                         f"({grid.describe()}), got shape {array.shape}")
    return array


def _emission_indicator(grid: BispectralGrid) -> np.ndarray:
    """(K, n_o): 1 where pair k emits in band o."""
    out = np.zeros((grid.n_pairs, grid.n_emission))
    out[np.arange(grid.n_pairs), grid.emission_index] = 1.0
    return out


def spectral_reflectance(values: Any, grid: BispectralGrid) -> np.ndarray:
    """The spectral BRDF of bispectral ``values`` (…, K): row sums ρ(λ_o) = Σ_i D(λ_o, λ_i).

    Returns
    -------
    numpy.ndarray
        (…, n_o) radiance factors on ``grid.emission_nm``.
    """
    return _pair_values(values, grid) @ _emission_indicator(grid)


def rgb_reflectance(values: Any, grid: BispectralGrid) -> np.ndarray:
    """The RGB BRDF (…, 3) of bispectral ``values``: the row sums reduced to linear sRGB under a
    uniform spectrum, ρ_c = Σ_o r̄_c(λ_o) ρ(λ_o) / Σ_o r̄_c(λ_o)."""
    curves = colour.srgb_cmfs(grid.emission_nm)
    return spectral_reflectance(values, grid) @ (curves / curves.sum(axis=0))


def _pair_product(values: Any, grid: BispectralGrid, out_curves: np.ndarray,
                  in_spectra: np.ndarray) -> np.ndarray:
    """Tₒᵀ D U for each sample (…, a, b): Tₒ (n_o, a) output curves, U (n_i, b) the spectrum
    each input channel stands for."""
    pairs = _pair_values(values, grid)
    # one matrix product (BLAS) with the pairs' (a, b) weights, not a three-operand einsum
    # (30 000 samples × 170 pairs × 4 × 4: 116 → 21 ms; equal to 7e-16 relative)
    weights = np.einsum("ka,kb->kab", out_curves[grid.emission_index],
                        in_spectra[grid.excitation_index])
    return (pairs @ weights.reshape(len(weights), -1)).reshape(*pairs.shape[:-1],
                                                               *weights.shape[1:])


def rgbu_cmfs(band_centres_nm: Any) -> np.ndarray:
    """T of the reduced representation with the UV band: [r̄ ḡ b̄ ū] (n, 4) band means."""
    return np.concatenate([colour.srgb_cmfs(band_centres_nm),
                           colour.uv_band(band_centres_nm)[:, None]], axis=1)


def integrated_upsampling(excitation_nm: Any) -> np.ndarray:
    """Xᵢ N⁻¹: the x̄, ȳ, z̄ curves each normalised to unit sum (n_i, 3) — the spectrum an XYZ
    input channel stands for in the seed's integration."""
    curves = colour.xyz_cmfs(excitation_nm)
    return curves / curves.sum(axis=0)


def reduced_upsampling(excitation_nm: Any, *, uv_band: bool = True) -> np.ndarray:
    """(Tᵢᵀ)⁺ = Tᵢ (TᵢᵀTᵢ)⁻¹: the minimum-norm spectrum of each channel unit (Fichet et al.);
    Tᵢ = [r̄ ḡ b̄ ū] with the UV band, [r̄ ḡ b̄] without. (n_i, 4) or (n_i, 3)."""
    curves = rgbu_cmfs(excitation_nm) if uv_band else colour.srgb_cmfs(excitation_nm)
    return curves @ np.linalg.inv(curves.T @ curves)


def rgbxrgb_integrated(values: Any, grid: BispectralGrid) -> np.ndarray:
    """The seed's RGB×RGB matrix (…, 3, 3) of bispectral ``values``, in linear sRGB.

    M = A (Xₒᵀ D Xᵢ N⁻¹) A⁻¹: the matrix integrated over the CIE 1931 curves (Xₒ on the
    emission, Xᵢ on the excitation bands; N = diag(Σ_λ Xᵢ) makes each input curve a unit
    spectrum), taken to sRGB primaries by A = M_XYZ→sRGB. Applied as ``rgb_out = M @ rgb_in``.
    """
    xyz = _pair_product(values, grid, colour.xyz_cmfs(grid.emission_nm),
                        integrated_upsampling(grid.excitation_nm))
    return colour.XYZ_TO_LINEAR_SRGB @ xyz @ colour.LINEAR_SRGB_TO_XYZ


def rgbxrgb_reduced(values: Any, grid: BispectralGrid, *, uv_band: bool = True) -> np.ndarray:
    """Fichet, Belcour and Barla's reduced matrix of bispectral ``values``: M = Tₒᵀ D (Tᵢᵀ)⁺.

    Their (TᵀT)⁻¹Tᵀ F T with T = Tᵢ and F = Dᵀ, transposed to act on column vectors; T the
    linear-sRGB CMFs plus their UV band ū (`uv_band`, default) or without it. Applied as
    ``rgbu_out = M @ rgbu_in``; the first three rows are the displayed RGB.

    Returns
    -------
    numpy.ndarray
        (…, 4, 4) RGBU × RGBU with the UV band, (…, 3, 3) RGB × RGB without.
    """
    curves = rgbu_cmfs if uv_band else colour.srgb_cmfs
    return _pair_product(values, grid, curves(grid.emission_nm),
                         reduced_upsampling(grid.excitation_nm, uv_band=uv_band))


# -- lighting --------------------------------------------------------------------------------------
def check_renderable(grid: BispectralGrid, *, what: str = "grid") -> None:
    """Refuse a grid whose bands do not cover `VISIBLE_RANGE_NM` on both axes (one line)."""
    low, high = VISIBLE_RANGE_NM
    for axis, edges in (("λ_o", grid.emission_edges_nm), ("λ_i", grid.excitation_edges_nm)):
        if edges[0] > low + TOLERANCE_NM or edges[-1] < high - TOLERANCE_NM:
            raise BrrdfError(f"{what}: covers {axis} {edges[0]:g}–{edges[-1]:g} nm; a rendering "
                             f"needs {low:g}–{high:g} nm ({grid.describe()})")


@dataclass(frozen=True, eq=False)
class Lighting:
    """An illuminant on a grid's bands, scaled so a perfect white reflector has Y = 1.

    Attributes
    ----------
    excitation_energy, emission_energy
        Band-integrated irradiance on the excitation and emission bands (relative).
    emission_xyz
        CIE 1931 x̄ȳz̄ band means on the emission bands (n_o, 3).
    white_xyz
        XYZ of a perfect white Lambertian reflector lit at normal incidence (Y = 1): the
        CIELAB reference of every preview under this illuminant.
    illuminant_rgbu
        The illuminant's linear sRGB and UV-band value on the excitation bands, Tᵢᵀ E (what an
        RGB/RGBU engine lights with; the first three are its sRGB).
    """

    grid: BispectralGrid
    illuminant: str
    excitation_energy: np.ndarray
    emission_energy: np.ndarray
    emission_xyz: np.ndarray
    white_xyz: np.ndarray
    illuminant_rgbu: np.ndarray

    @property
    def illuminant_rgb(self) -> np.ndarray:
        """The illuminant's linear sRGB (3,)."""
        return self.illuminant_rgbu[:3]

    @property
    def exposure(self) -> float:
        """Display scale putting the white's largest linear sRGB channel at 1 (never clips a
        white; a D65 white is (1, 1, 1))."""
        return float(1.0 / np.max(colour.xyz_to_linear_srgb(self.white_xyz)))


def lighting(grid: BispectralGrid, illuminant: str | colour.Illuminant) -> Lighting:
    """The `Lighting` of ``illuminant`` (a name or `colour.Illuminant`) on ``grid``.

    Raises
    ------
    BrrdfError
        An unknown illuminant, a grid that does not cover the visible range, or an illuminant
        that puts no light on the grid's emission bands.
    """
    check_renderable(grid)
    source = colour.illuminant(illuminant) if isinstance(illuminant, str) else illuminant
    excitation = source.band_energy(grid.excitation_nm)
    emission = source.band_energy(grid.emission_nm)
    cmfs = colour.xyz_cmfs(grid.emission_nm)
    white = emission @ cmfs
    if not white[1] > 0:
        raise BrrdfError(f"illuminant {source.name}: no light in the emission bands "
                         f"{grid.emission_edges_nm[0]:g}–{grid.emission_edges_nm[-1]:g} nm")
    scale = 1.0 / white[1]
    rgbu = rgbu_cmfs(grid.excitation_nm).T @ (excitation * scale)
    return Lighting(grid, source.name, excitation * scale, emission * scale, cmfs, white * scale,
                    rgbu)


def sample_xyz(values: Any, light: Lighting, representation: str = BISPECTRAL, *,
               uv_band: bool = True) -> np.ndarray:
    """XYZ (…, 3) of bispectral samples (…, K) lit at normal incidence, in one representation.

    Relative to ``light.white_xyz`` (Y = 1); multiply by cos θ_i for oblique light.
    ``uv_band`` selects the reduced representation with or without its UV band.

    Raises
    ------
    BrrdfError
        An unknown representation or values of the wrong length.
    """
    grid = light.grid
    pairs = _pair_values(values, grid)
    if representation == BISPECTRAL:
        weights = (light.excitation_energy[grid.excitation_index, None]
                   * light.emission_xyz[grid.emission_index])                     # (K, 3)
        return pairs @ weights
    if representation == SPECTRAL:
        reflectance = spectral_reflectance(pairs, grid)
        return reflectance @ (light.emission_energy[:, None] * light.emission_xyz)
    if representation == RGBXRGB:
        rgb = rgbxrgb_integrated(pairs, grid) @ light.illuminant_rgb
    elif representation == RGBXRGB_REDUCED:
        channels = light.illuminant_rgbu if uv_band else light.illuminant_rgb
        rgb = (rgbxrgb_reduced(pairs, grid, uv_band=uv_band) @ channels)[..., :3]
    elif representation == RGB:
        rgb = rgb_reflectance(pairs, grid) * light.illuminant_rgb
    else:
        raise BrrdfError(f"representation {representation!r}: unknown; expected one of "
                         f"{', '.join(REPRESENTATIONS)}")
    return colour.linear_srgb_to_xyz(rgb)


# -- the sphere ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SphereView:
    """Where light and camera are: turntable angle ``beta_rad`` (seed Fig. 4.4) and image size.

    ``geometry`` holds the keyword options of `processing.brrdf.geometry.sphere_angles`
    (``margin``, ``sphere_radius_mm``, ``camera_distance_mm``, ``light_distance_mm``); what it
    leaves out takes that function's defaults.
    """

    beta_rad: float = DEFAULT_BETA_RAD
    resolution: tuple[int, int] = DEFAULT_RESOLUTION
    geometry: dict[str, float] = field(default_factory=lambda: {"margin": DEFAULT_MARGIN})


@dataclass(frozen=True, eq=False)
class SphereRendering:
    """The sample sphere in one representation under one illuminant.

    Attributes
    ----------
    xyz
        (H, W, 3) CIE XYZ relative to ``white_xyz`` (Y = 1); zero off ``mask``.
    mask
        (H, W) bool: pixels of the lit, visible sphere (the pixels every metric is over).
    white_xyz
        The CIELAB reference white (the illuminant's, Y = 1).
    exposure
        Display scale of `linear_srgb` (`Lighting.exposure`).
    """

    representation: str
    illuminant: str
    xyz: np.ndarray
    mask: np.ndarray
    white_xyz: np.ndarray
    exposure: float

    def linear_srgb(self) -> np.ndarray:
        """(H, W, 3) linear sRGB at the display exposure, unclipped."""
        return colour.xyz_to_linear_srgb(self.xyz) * self.exposure

    def srgb(self) -> np.ndarray:
        """(H, W, 3) encoded sRGB in [0, 1], clipped: the image as shown and saved."""
        return colour.encode_srgb(self.linear_srgb())


def material_samples(material: Any, theta_o: np.ndarray, theta_i: np.ndarray,
                     phi_d: np.ndarray, *, grid: BispectralGrid | None = None
                     ) -> tuple[BispectralGrid, np.ndarray]:
    """A material's grid and its bispectral values at N angle triples: (grid, (N or 1, K)).

    A `ReradiationMatrix` is resampled onto ``grid`` (default: the studio's) and Lambertian
    (one row for every angle); a table is looked up; a `GonioMaterial`-like object evaluated.

    Raises
    ------
    BrrdfError
        The matrix does not cover the grid, or ``material`` is none of these.
    """
    if isinstance(material, ReradiationMatrix):
        grid = default_grid() if grid is None else grid
        return grid, resample(material, grid)[None, :]
    if hasattr(material, "lookup") and hasattr(material, "grid"):
        return material.grid, np.asarray(material.lookup(theta_o, theta_i, phi_d), np.float64)
    if hasattr(material, "evaluate"):
        grid = default_grid() if grid is None else grid
        return grid, np.asarray(material.evaluate(theta_o, theta_i, phi_d, grid), np.float64)
    raise BrrdfError(f"material: expected a BRRDF table, a reradiation matrix or a goniometer "
                     f"material, got {type(material).__name__}")


def render_spheres(material: Any, illuminant: str | colour.Illuminant,
                   representations: tuple[str, ...] = REPRESENTATIONS, *,
                   view: SphereView = SphereView(), grid: BispectralGrid | None = None,
                   uv_band: bool = True) -> dict[str, SphereRendering]:
    """The sample sphere under ``illuminant`` in each of ``representations`` (one lookup).

    Parameters
    ----------
    material
        A `BrrdfTable`, a `ReradiationMatrix` (Lambertian) or a goniometer material.
    illuminant
        A name (`processing.brrdf.colour.illuminant`) or an `Illuminant`.
    representations
        Any of `REPRESENTATIONS`.
    view
        Turntable angle and image size.
    grid
        The grid a matrix or goniometer material is rendered on (default: the studio's).
    uv_band
        Give the reduced RGB×RGB its UV band (Fichet et al.; default) or not.

    Returns
    -------
    dict
        representation → `SphereRendering`.

    Raises
    ------
    BrrdfError
        Unknown representation or illuminant, a material that does not cover the grid, a
        grid that does not cover the visible range, or a view without a lit, seen pixel.
    """
    unknown = [r for r in representations if r not in REPRESENTATIONS]
    if unknown or not representations:
        raise BrrdfError(f"representation {', '.join(map(repr, unknown)) or '(none)'}: "
                         f"expected one of {', '.join(REPRESENTATIONS)}")
    angles = sphere_angles(view.beta_rad, view.resolution, **view.geometry)
    mask = np.asarray(angles.mask, dtype=bool)
    if not mask.any():
        raise BrrdfError(f"view: no pixel of the sphere is both lit and seen at β = "
                         f"{math.degrees(view.beta_rad):g}°")
    theta_o, theta_i, phi_d = (np.asarray(a, np.float64)[mask]
                               for a in (angles.theta_o, angles.theta_i, angles.phi_d))
    grid, values = material_samples(material, theta_o, theta_i, phi_d, grid=grid)
    light = lighting(grid, illuminant)
    # Irradiance on a surface tilted by θ_i: the radiance factor multiplies cos θ_i · E.
    cosine = np.cos(theta_i)[:, None]
    out = {}
    for representation in representations:
        xyz = np.zeros(mask.shape + (3,))
        xyz[mask] = sample_xyz(values, light, representation, uv_band=uv_band) * cosine
        out[representation] = SphereRendering(representation, light.illuminant, xyz, mask,
                                              light.white_xyz, light.exposure)
    return out


def render_sphere(material: Any, illuminant: str | colour.Illuminant,
                  representation: str = BISPECTRAL, *, view: SphereView = SphereView(),
                  grid: BispectralGrid | None = None, uv_band: bool = True
                  ) -> SphereRendering:
    """The sample sphere under ``illuminant`` in one representation (`render_spheres`)."""
    return render_spheres(material, illuminant, (representation,), view=view, grid=grid,
                          uv_band=uv_band)[representation]


# -- metrics ---------------------------------------------------------------------------------------
def delta_e2000_to_bispectral(rendering: SphereRendering, bispectral: SphereRendering
                              ) -> dict[str, float]:
    """ΔE2000 of ``rendering`` to the ``bispectral`` one over the sphere's pixels.

    CIELAB of both relative to the illuminant's white (unclipped XYZ, independent of the
    display exposure).

    Returns
    -------
    dict
        ``{"mean": …, "p95": …}``: the mean and the 95th percentile over the masked pixels.

    Raises
    ------
    BrrdfError
        The two renderings are not of the same view and illuminant.
    """
    if (rendering.mask.shape != bispectral.mask.shape
            or not np.array_equal(rendering.mask, bispectral.mask)
            or not np.allclose(rendering.white_xyz, bispectral.white_xyz)):
        raise BrrdfError("delta_e2000_to_bispectral: the renderings differ in view or "
                         "illuminant")
    mask = rendering.mask
    if not mask.any():
        raise BrrdfError("delta_e2000_to_bispectral: no lit, visible sphere pixel")
    delta = colour.delta_e2000(rendering.xyz[mask], bispectral.xyz[mask], rendering.white_xyz)
    return {"mean": float(np.mean(delta)), "p95": float(np.percentile(delta, 95.0))}


def errors_to_bispectral(renderings: dict[str, SphereRendering]) -> dict[str, dict[str, float]]:
    """`delta_e2000_to_bispectral` of each rendering of `render_spheres` (which must include
    the bispectral one): representation → ``{"mean": …, "p95": …}``."""
    if BISPECTRAL not in renderings:
        raise BrrdfError("errors_to_bispectral: the renderings lack the bispectral one")
    reference = renderings[BISPECTRAL]
    return {name: delta_e2000_to_bispectral(rendering, reference)
            for name, rendering in renderings.items()}


def mean_srgb(rendering: SphereRendering) -> list[float]:
    """Mean encoded sRGB (in [0, 1], as displayed) over the sphere's lit, visible pixels."""
    if not rendering.mask.any():
        raise BrrdfError("mean_srgb: no lit, visible sphere pixel")
    return [float(v) for v in rendering.srgb()[rendering.mask].mean(axis=0)]


def write_png(path: str | Path, rendering: SphereRendering) -> Path:
    """Save the encoded sRGB image of ``rendering`` as an 8-bit PNG, atomically.

    Raises
    ------
    processing.io.atomic.WriteError
        The file cannot be written (nothing is left behind).
    """
    import cv2  # only when writing

    image = np.round(rendering.srgb() * 255.0).astype(np.uint8)
    path = Path(path)
    with atomic_path(path) as temporary:
        if not cv2.imwrite(str(temporary), np.ascontiguousarray(image[..., ::-1])):
            raise WriteError(f"{path}: cannot write the PNG image")
    return path
