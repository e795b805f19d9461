"""Materials of the virtual goniometer: a measured reradiation matrix × an angular model.

A material's radiance factor f̃ = π·f (``notes/brrdf.md``) is a sum of three separable terms
(seed Eq. 4.7), so it is of low rank but not separable (Eq. 4.6):

    f̃(ω_o, ω_i, λ_o, λ_i) = [R + (1 − a)·Φ](λ_o, λ_i) · 1
                            + [a·Φ](λ_o, λ_i) · cos θ_o
                            + [k_s·I](λ_o, λ_i) · F(θ_d) · W(θ_h, θ_i, θ_o)

- R: the reflectance (the matrix's diagonal), reflected diffusely (Lambertian);
- Φ: the fluorescence (the matrix's cells with λ_i < λ_o), close to Lambertian but weakly
  directional: (1 − a) + a·cos θ_o, a = ``fluorescence_directionality`` (0.15 by default —
  emission from inside a layer is slightly dimmer at grazing exit, seed §4.5 citing Zastrow);
- a white specular lobe of a clear coat: the unpolarised Fresnel reflectance F of a dielectric
  of index ``ior`` at the half-angle difference θ_d times the isotropic Ward lobe
  W = exp(−tan²θ_h / α²) / (4 α² √(cos θ_i cos θ_o)) (the radiance factor of Ward's BRDF with
  ρ_s = 1), scaled by ``specular``.

At normal viewing (θ_o = 0) and away from the highlight f̃ is the matrix itself, so the
matrix keeps the meaning it had in the bispectrometer. Every term is reciprocal except the
directional fluorescence — a non-fluorescent material obeys Helmholtz reciprocity, the
property the reciprocity check of seed §4.4.2 relies on.

Materials: the measured BFC files shipped in ``resources/materials`` (by file stem, e.g.
``TEXTYELL``), any BFC/CSV file by path, and two built-ins: ``spectralon`` (a 99 % Lambertian
white standard, wavelength-preserving, for the spectral calibration) and ``glossy-red`` (a
non-fluorescent red paint with a clear coat, for the reciprocity check).

Angles follow ``notes/brrdf.md``: θ_o, θ_i ∈ [0, π/2], φ_d ∈ [0, π] the azimuth difference
(φ_d = π with θ_o = θ_i is the mirror direction).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from processing.brrdf import optics
from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import TOLERANCE_NM, BispectralGrid
from processing.brrdf.reradiation import ReradiationMatrix, read_matrix, resample

SPECTRALON = "spectralon"
GLOSSY_RED = "glossy-red"
BUILTIN_MATERIALS = (SPECTRALON, GLOSSY_RED)
SPECTRALON_REFLECTANCE = 0.99

#: Names of the three angular terms, in the order of `GonioMaterial.angular_terms`.
TERMS = ("diffuse", "directional fluorescence", "specular")


@dataclass(frozen=True)
class AngularModel:
    """The angular part of a virtual material (see the module docstring).

    Parameters
    ----------
    specular
        Scale k_s of the Fresnel-weighted Ward lobe (0: matte).
    roughness
        Ward's α (≈ the lobe's angular width in radians).
    ior
        Refractive index of the clear coat (Fresnel; 1.5: F = 4 % at normal incidence).
    fluorescence_directionality
        a in (1 − a) + a·cos θ_o, 0 … 1 (0: Lambertian fluorescence).

    Raises
    ------
    BrrdfError
        A parameter outside its range.
    """

    specular: float = 1.0
    roughness: float = 0.05
    ior: float = 1.5
    fluorescence_directionality: float = 0.15

    def __post_init__(self) -> None:
        checks = (("specular", self.specular, 0.0, 100.0), ("roughness", self.roughness, 1e-3, 1.0),
                  ("ior", self.ior, 1.0 + 1e-6, 4.0),
                  ("fluorescence_directionality", self.fluorescence_directionality, 0.0, 1.0))
        for name, value, low, high in checks:
            if not isinstance(value, (int, float)) or isinstance(value, bool) \
                    or not math.isfinite(value) or not low <= value <= high:
                raise BrrdfError(f"material `{name}` must be a number in [{low:g}, {high:g}], "
                                 f"got {value!r}")

    def to_dict(self) -> dict[str, float]:
        return {"specular": float(self.specular), "roughness": float(self.roughness),
                "ior": float(self.ior),
                "fluorescence_directionality": float(self.fluorescence_directionality)}


MATTE = AngularModel(specular=0.0)
ANGULAR_KEYS = tuple(AngularModel().to_dict())


def fresnel_dielectric(cos_theta: np.ndarray, ior: float) -> np.ndarray:
    """Unpolarised Fresnel reflectance from air onto a dielectric of index ``ior``."""
    cos_i = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)
    sin2_t = (1.0 - cos_i ** 2) / ior ** 2
    cos_t = np.sqrt(np.clip(1.0 - sin2_t, 0.0, None))
    rs = (cos_i - ior * cos_t) / (cos_i + ior * cos_t)
    rp = (ior * cos_i - cos_t) / (ior * cos_i + cos_t)
    return 0.5 * (rs ** 2 + rp ** 2)


def half_angles(theta_o: np.ndarray, theta_i: np.ndarray, phi_d: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """cos θ_h (half vector to the normal) and cos θ_d (half vector to ω_i) of angle triples."""
    theta_o, theta_i, phi_d = np.broadcast_arrays(np.asarray(theta_o, float),
                                                  np.asarray(theta_i, float),
                                                  np.asarray(phi_d, float))
    cos_o, cos_i = np.cos(theta_o), np.cos(theta_i)
    cos_io = np.sin(theta_i) * np.sin(theta_o) * np.cos(phi_d) + cos_i * cos_o   # ω_i·ω_o
    norm = np.sqrt(np.clip(2.0 + 2.0 * cos_io, 1e-300, None))                    # |ω_i + ω_o|
    cos_h = np.clip((cos_i + cos_o) / norm, 0.0, 1.0)
    cos_d = np.clip(norm / 2.0, 0.0, 1.0)                                        # (1 + ω_i·ω_o)/|h|
    return cos_h, cos_d


def angular_terms(model: AngularModel, theta_o: Any, theta_i: Any, phi_d: Any) -> np.ndarray:
    """The three angular factors (`TERMS`) at the angle triples: (3, …) float64."""
    theta_o, theta_i, phi_d = np.broadcast_arrays(np.asarray(theta_o, float),
                                                  np.asarray(theta_i, float),
                                                  np.asarray(phi_d, float))
    cos_o = np.clip(np.cos(theta_o), 0.0, 1.0)
    cos_i = np.clip(np.cos(theta_i), 0.0, 1.0)
    diffuse = np.ones_like(cos_o)
    directional = cos_o.copy()
    if model.specular == 0.0:
        return np.stack([diffuse, directional, np.zeros_like(cos_o)])
    cos_h, cos_d = half_angles(theta_o, theta_i, phi_d)
    alpha2 = model.roughness ** 2
    tan2_h = (1.0 - cos_h ** 2) / np.clip(cos_h ** 2, 1e-300, None)
    with np.errstate(under="ignore"):
        ward = np.exp(-tan2_h / alpha2) / (4.0 * alpha2 * np.sqrt(np.clip(cos_i * cos_o, 1e-6,
                                                                          None)))
    specular = model.specular * fresnel_dielectric(cos_d, model.ior) * ward
    return np.stack([diffuse, directional, specular])


@dataclass(frozen=True, eq=False)
class GonioMaterial:
    """A sample of the virtual goniometer: a reradiation matrix and an angular model.

    Parameters
    ----------
    name
        What the material is called (a file stem, a built-in name).
    matrix
        The measured Donaldson matrix (radiance-factor convention).
    angular
        The angular model.
    origin
        How to get the material again: a built-in name, a shipped material's stem or a path.
    """

    name: str
    matrix: ReradiationMatrix
    angular: AngularModel = field(default_factory=AngularModel)
    origin: str = ""

    # -- spectral parts ---------------------------------------------------------------------
    @cached_property
    def spectral_terms(self) -> tuple[ReradiationMatrix, ReradiationMatrix, ReradiationMatrix]:
        """The three spectral matrices of `TERMS`, on the matrix's own axes."""
        m = self.matrix
        diagonal = np.abs(m.emission_nm[:, None] - m.excitation_nm[None, :]) <= TOLERANCE_NM
        fluorescence = np.where(m.fluorescence_mask(), m.values, 0.0)
        a = self.angular.fluorescence_directionality
        diffuse = np.where(diagonal, m.values, 0.0) + (1.0 - a) * fluorescence
        specular = np.where(diagonal, self.angular.specular, 0.0)
        return tuple(ReradiationMatrix(m.emission_nm, m.excitation_nm, values,
                                       source=f"{self.name} ({term})")
                     for term, values in zip(TERMS, (diffuse, a * fluorescence, specular)))

    def pair_terms(self, grid: BispectralGrid) -> np.ndarray:
        """(3, K): each spectral term resampled onto ``grid`` (`reradiation.resample`).

        Raises
        ------
        BrrdfError
            The matrix does not cover the grid.
        """
        try:
            return np.stack([resample(term, grid) for term in self.spectral_terms])
        except BrrdfError as exc:
            raise BrrdfError(f"material {self.name}: {exc}") from None

    def evaluate(self, theta_o: Any, theta_i: Any, phi_d: Any, grid: BispectralGrid
                 ) -> np.ndarray:
        """The true radiance factor f̃ at the angle triples on ``grid``: (…, K) float64."""
        terms = angular_terms(self.angular, theta_o, theta_i, phi_d)
        return np.einsum("c...,ck->...k", terms, self.pair_terms(grid))

    @cached_property
    def fine_terms(self) -> np.ndarray:
        """(3, N, N) the spectral terms on `optics.WAVELENGTHS_NM` (emission × excitation).

        Each is a Donaldson matrix of 2 nm bands: the reflectance interpolated on the diagonal
        (held constant beyond the matrix's ends), the fluorescence resampled by
        `reradiation.resample` (band-integrated over each 2 nm excitation band), zero where the
        matrix has no data. Band-integrating it over a grid's bands gives `pair_terms`.
        """
        return np.stack([fine_matrix(term) for term in self.spectral_terms])

    def with_angular(self, **changes: float) -> GonioMaterial:
        """The same matrix with some angular parameters changed (`AngularModel` fields)."""
        unknown = sorted(set(changes) - set(ANGULAR_KEYS))
        if unknown:
            raise BrrdfError(f"unknown material parameter(s) {', '.join(unknown)}; known: "
                             f"{', '.join(ANGULAR_KEYS)}")
        return replace(self, angular=replace(self.angular, **changes))

    def to_dict(self) -> dict[str, Any]:
        """What identifies the material (JSON-able): name, origin, angular model, axes."""
        return {"name": self.name, "origin": self.origin, **self.angular.to_dict(),
                "emission_nm": [float(self.matrix.emission_nm[0]),
                                float(self.matrix.emission_nm[-1])],
                "excitation_nm": [float(self.matrix.excitation_nm[0]),
                                  float(self.matrix.excitation_nm[-1])],
                "fluorescent": bool(np.any(self.matrix.values[self.matrix.fluorescence_mask()]
                                           > 1e-3))}


def fine_matrix(matrix: ReradiationMatrix) -> np.ndarray:
    """``matrix`` on `optics.WAVELENGTHS_NM` × `optics.WAVELENGTHS_NM` (2 nm bands)."""
    wavelengths = optics.WAVELENGTHS_NM
    half = optics.STEP_NM / 2.0
    out = np.zeros((wavelengths.size, wavelengths.size))
    own = matrix.grid
    diagonal_nm = matrix.diagonal_nm
    if diagonal_nm.size:
        out[np.diag_indices(wavelengths.size)] = np.interp(wavelengths, diagonal_nm,
                                                           matrix.reflectance)
    # The fine bands that lie within the matrix's bands (and its diagonal, which `resample`
    # needs for the fine diagonal pairs); elsewhere the matrix knows no fluorescence.
    em = wavelengths[(wavelengths - half >= own.emission_edges_nm[0] - 1e-9)
                     & (wavelengths + half <= own.emission_edges_nm[-1] + 1e-9)]
    if diagonal_nm.size:
        em = em[(em >= diagonal_nm[0] - TOLERANCE_NM) & (em <= diagonal_nm[-1] + TOLERANCE_NM)]
    ex = wavelengths[(wavelengths - half >= own.excitation_edges_nm[0] - 1e-9)
                     & (wavelengths + half <= own.excitation_edges_nm[-1] + 1e-9)]
    if em.size < 2 or ex.size < 2 or not matrix.fluorescence_mask().any():
        return out
    sub = BispectralGrid(ex, em)
    fluorescence = np.nan_to_num(sub.to_matrix(resample(matrix, sub)), nan=0.0)
    fluorescence[np.abs(em[:, None] - ex[None, :]) <= TOLERANCE_NM] = 0.0
    rows = np.searchsorted(wavelengths, em)
    columns = np.searchsorted(wavelengths, ex)
    out[np.ix_(rows, columns)] += fluorescence
    return out


# -- the materials there are ------------------------------------------------------------------
def _materials_dir() -> Path:
    from resources import resource_path  # resources is a data package, not a layer
    return resource_path("materials")


def _shipped_files() -> dict[str, Path]:
    folder = _materials_dir()
    if not folder.is_dir():
        return {}
    return {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() == ".bfc"}


def shipped_materials() -> list[str]:
    """Stems of the BFC files shipped in ``resources/materials`` (sorted)."""
    return sorted(_shipped_files())


def material_names() -> list[str]:
    """Every name `load_material` knows without a path: built-ins, then shipped BFC files."""
    return [*BUILTIN_MATERIALS, *shipped_materials()]


def builtin_material(name: str) -> GonioMaterial:
    """``spectralon`` or ``glossy-red`` (module docstring)."""
    wavelengths = np.arange(300.0, 781.0, 10.0)
    if name == SPECTRALON:
        values = SPECTRALON_REFLECTANCE * np.eye(wavelengths.size)
        matrix = ReradiationMatrix(wavelengths, wavelengths, values,
                                   comments=("Spectralon, 99 % Lambertian (virtual)",),
                                   source=SPECTRALON)
        return GonioMaterial(SPECTRALON, matrix, MATTE, origin=SPECTRALON)
    if name == GLOSSY_RED:
        reflectance = 0.05 + 0.65 / (1.0 + np.exp(-(wavelengths - 600.0) / 15.0))
        matrix = ReradiationMatrix(wavelengths, wavelengths, np.diag(reflectance),
                                   comments=("glossy red paint, non-fluorescent (virtual)",),
                                   source=GLOSSY_RED)
        return GonioMaterial(GLOSSY_RED, matrix, AngularModel(roughness=0.08), origin=GLOSSY_RED)
    raise BrrdfError(f"no built-in material {name!r}; built-ins: {', '.join(BUILTIN_MATERIALS)}")


def load_material(spec: str | Path, **angular: float) -> GonioMaterial:
    """The material ``spec`` names, with optional angular parameters (`AngularModel` fields).

    Parameters
    ----------
    spec
        A built-in name (``spectralon``, ``glossy-red``), the stem of a shipped BFC file
        (``TEXTYELL``, case-insensitive), or the path of a BFC or CSV reradiation matrix.
    **angular
        ``specular``, ``roughness``, ``ior``, ``fluorescence_directionality``.

    Raises
    ------
    BrrdfError
        An unknown name, an unreadable matrix file, or a bad angular parameter.
    """
    text = str(spec).strip()
    if not text:
        raise BrrdfError("material: empty name; give a built-in, a shipped BFC name or a path")
    if text.lower() in BUILTIN_MATERIALS:
        material = builtin_material(text.lower())
    else:
        path = Path(text)
        if not (path.suffix or "/" in text or "\\" in text):
            shipped = {stem.lower(): (stem, file) for stem, file in _shipped_files().items()}
            if text.lower() not in shipped:
                raise BrrdfError(f"no material {text!r}; known: {', '.join(material_names())} "
                                 "(or give the path of a BFC or CSV file)")
            origin, path = shipped[text.lower()]
        else:
            origin = str(path)
        matrix = read_matrix(path)
        material = GonioMaterial(path.stem, matrix, AngularModel(), origin=origin)
    return material.with_angular(**angular) if angular else material
