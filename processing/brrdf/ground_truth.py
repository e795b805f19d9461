"""What a simulated goniometer session knows to be true: the material's BRRDF on the bins.

`ground_truth_table` evaluates the material (`processing.brrdf.materials`) at the bin centres
of a `processing.brrdf.table.BrrdfTable`, in the radiance-factor convention, on the bands the
instrument's own filters define (`instrument_pair_terms`): a 20 nm sample of the grid means
what a perfectly calibrated, noise-free, crosstalk-free goniometer with these pass bands
reports — exactly what a perfect measurement binned on that grid would hold. (Against the box
bands of `processing.brrdf.reradiation.resample` — the BFC file on the grid — even that perfect
instrument differs by 1–3 % RMS, the filters' band shape: `box_pair_terms` gives those.) `ground_truth_attributes` is the session's ``ground_truth`` attribute
(material, goniometer setup, spectral chain, grid, bins, the table's file name), from which the
true f̃ at any angles can also be recomputed (`material_from_attributes`). A simulated session
keeps the table beside its store as ``ground_truth.brrdf.zarr`` (`GROUND_TRUTH_TABLE`), as a
simulated scan keeps ``ground_truth.ply``.
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from processing.brrdf import optics
from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import BispectralGrid, default_grid
from processing.brrdf.materials import GonioMaterial, angular_terms, load_material
from processing.brrdf.simulation import GoniometerSetup
from processing.brrdf.store import write_brrdf
from processing.brrdf.table import DEFAULT_BINS, BrrdfTable, bin_centres

GROUND_TRUTH_TABLE = "ground_truth.brrdf.zarr"
CONVENTION = ("radiance factor f̃ = π·f per wavelength pair, on the instrument's pass bands "
              "(notes/brrdf.md)")


def instrument_pair_terms(material: GonioMaterial, grid: BispectralGrid, chain=None
                          ) -> np.ndarray:
    """(3, K) the material's spectral terms as the instrument's pass bands see them.

    Per pair k and term A (on the fine wavelengths): the capture's signal Σ w_cam A w_light of
    the nominal chain, less — for a fluorescence pair — the wavelength-preserving light that
    leaks through the two filters' overlap (crosstalk), over the chain's response r_k
    (`processing.brrdf.calibration.SpectralChain`).
    """
    from processing.brrdf.calibration import goniometer_chain

    chain = chain or goniometer_chain(grid)
    response = chain.response(grid)
    terms = []
    for fine in material.fine_terms:                      # (M, M) emission × excitation
        signal = chain.signal(fine)
        leak = np.einsum("ka,a,ka->k", chain.detection, np.diagonal(fine), chain.illumination)
        terms.append(np.where(grid.diagonal, signal, signal - leak) / response)
    return np.stack(terms)


def box_pair_terms(material: GonioMaterial, grid: BispectralGrid) -> np.ndarray:
    """(3, K) the material's spectral terms on the grid's box bands (`reradiation.resample`)."""
    return material.pair_terms(grid)


def ground_truth_table(material: GonioMaterial, grid: BispectralGrid | None = None,
                       bins: Any = DEFAULT_BINS) -> BrrdfTable:
    """The true BRRDF of ``material`` at the bin centres of a ``bins`` table on ``grid``.

    Parameters
    ----------
    material
        The simulated sample.
    grid
        The wavelength pairs (default: the seed's 170).
    bins
        (n_θo, n_θi, n_φd), e.g. `processing.brrdf.table.SPECULAR_BINS` for a glossy sample.

    Returns
    -------
    BrrdfTable
        A finished table (every bin counted once), its metadata naming the material.

    Raises
    ------
    BrrdfError
        The material's matrix does not cover the grid, or bad ``bins``.
    """
    grid = grid or default_grid()
    theta_o, theta_i, phi_d = bin_centres(bins)
    pair_terms = instrument_pair_terms(material, grid)                  # (3, K)
    values = np.empty((theta_o.size, theta_i.size, phi_d.size, grid.n_pairs))
    inner = np.meshgrid(theta_i, phi_d, indexing="ij")
    for index, angle in enumerate(theta_o):     # one θ_o slice at a time keeps memory low
        terms = angular_terms(material.angular, angle, *inner)          # (3, n_θi, n_φd)
        values[index] = np.einsum("cij,ck->ijk", terms, pair_terms)
    metadata = {"kind": "ground truth", "material": material.to_dict(), "convention": CONVENTION,
                "provenance": {"source": "virtual goniometer ground truth",
                               "material_settings": _settings(material)}}
    return BrrdfTable.from_values(grid, values, metadata=metadata)


def write_ground_truth(folder: str | Path, material: GonioMaterial, *,
                       grid: BispectralGrid | None = None, bins: Any = DEFAULT_BINS) -> Path:
    """Write `ground_truth_table` as ``folder/ground_truth.brrdf.zarr`` (atomically; e.g. as
    the ``prepare`` of `devices.acquisition.start_session`).

    Raises
    ------
    BrrdfError
        The material does not cover the grid, or the store cannot be written.
    """
    return write_brrdf(Path(folder) / GROUND_TRUTH_TABLE, ground_truth_table(material, grid,
                                                                             bins))


def _settings(material: GonioMaterial) -> dict[str, Any]:
    return {"material": material.origin or material.name, **material.angular.to_dict()}


def optics_description(setup: GoniometerSetup) -> dict[str, Any]:
    """The spectral chain of ``setup`` (JSON-able): both filter models, sources, QE points."""
    return {"light_filter": asdict(setup.light_model), "camera_filter": asdict(setup.camera_model),
            "sources": list(optics.SOURCES), "filtered_sources": sorted(optics.FILTERED_SOURCES),
            "xenon": {"temperature_k": optics.XENON_TEMPERATURE_K,
                      "uv_half_nm": optics.XENON_UV_HALF_NM,
                      "uv_width_nm": optics.XENON_UV_WIDTH_NM},
            "led_integrated_irradiance": optics.LED_INTEGRATED_IRRADIANCE,
            "fine_grid_nm": [float(optics.WAVELENGTHS_NM[0]), float(optics.WAVELENGTHS_NM[-1]),
                             optics.STEP_NM]}


def ground_truth_attributes(material: GonioMaterial, setup: GoniometerSetup, *,
                            grid: BispectralGrid | None = None, bins: Any = DEFAULT_BINS,
                            angles_deg: list[float] | None = None,
                            material_settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``ground_truth`` attribute of a simulated goniometer session (JSON-able).

    ``material_settings`` are the camera settings that mount the sample
    (`devices.sim.goniometer.SimGonioCamera.material_settings`); `material_from_attributes`
    rebuilds the material from them.
    """
    grid = grid or default_grid()
    settings = dict(material_settings or _settings(material))
    return {"material": material.to_dict(), "material_settings": settings,
            "setup": setup.to_dict(), "optics": optics_description(setup),
            "grid": grid.to_dict(), "bins": [int(b) for b in BrrdfTable(grid, bins).bins],
            "table_file": GROUND_TRUTH_TABLE, "convention": CONVENTION,
            **({"angles_deg": [float(a) for a in angles_deg]} if angles_deg is not None else {})}


def material_from_attributes(attributes: dict[str, Any]) -> GonioMaterial:
    """The material a ``ground_truth`` attribute describes (its ``material_settings``).

    Raises
    ------
    BrrdfError
        No or bad ``material_settings``, or the material cannot be loaded.
    """
    settings = attributes.get("material_settings") if isinstance(attributes, dict) else None
    if not isinstance(settings, dict) or not isinstance(settings.get("material"), str):
        raise BrrdfError("ground_truth.material_settings: expected a table with the `material` "
                         f"name, got {settings!r:.80}")
    angular = {k: v for k, v in settings.items() if k != "material"}
    return load_material(settings["material"], **angular)


def true_values(material: GonioMaterial, grid: BispectralGrid, theta_o: Any, theta_i: Any,
                phi_d: Any, *, bands: str = "instrument") -> np.ndarray:
    """The true f̃ (…, K) at the angle triples, on the instrument's bands or the box bands."""
    terms = (instrument_pair_terms(material, grid) if bands == "instrument"
             else box_pair_terms(material, grid))
    return np.einsum("c...,ck->...k", angular_terms(material.angular, theta_o, theta_i, phi_d),
                     terms)
