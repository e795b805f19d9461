"""What the BRRDF tab shows of a measurement, computed from stored data (Qt-free, device-free).

Each function turns a session, a table or a material into a small result the view draws:

- `session_pca`: the PCA of a session's key-angle captures as the plan computed it
  (`processing.brrdf.planning`): the eigen-spectra, the residual energy, the residual curve
  against the number of pairs, and the pairs the plan chose (its ``pca`` decision);
- `dry_run_estimate`: the captures and hours of a plan from a dry run (counts estimated);
- `key_progress`: how many pairs of each key angle and how many sparse captures are stored;
- `compare_angle`: the reconstructed table against the ground truth at one turntable angle,
  pixel by pixel (a simulated session);
- `render_previews`: the sample sphere under the preview illuminants in every representation,
  with each one's ΔE2000 to the bispectral rendering (`processing.brrdf.render`);
- `export_matrix`: the reradiation matrix of one angle of a table as BFC or CSV (the code of
  ``ltstudio brrdf export``);
- `reconstruct_measurement`: ``ltstudio brrdf reconstruct`` of a session with all of the above
  the tab shows of it.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from processing.brrdf.errors import BrrdfError

#: The preview image size (pixels per side): large enough to see the highlight.
PREVIEW_RESOLUTION = 160
#: The reconstructed table's name in its session folder.
TABLE_NAME = "BRRDF.zarr"
#: The reciprocity figure leaves the highlight out (half angle below this), as
#: ``brrdf reconstruct`` does: a narrow lobe's bin mean depends on where its samples fall.
RECIPROCITY_MIN_HALF_DEG = 10.0


def _no_check() -> None:
    return None


# -- the PCA of the key angles --------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PcaView:
    """The key angles' PCA and the plan's pair choice.

    ``basis`` holds the eigen-spectra (K × n) in the domain of the PCA (saturated when
    ``saturated``); `eigen_matrix` gives one as a λ_o × λ_i matrix. ``residual_energy`` is the
    share of the centred energy left after 0, 1, … components; ``residual_curve`` the relative
    RMS error of reconstructing the key samples from 1, 2, … pairs.
    """

    grid: Any
    mean: np.ndarray
    basis: np.ndarray
    residual_energy: np.ndarray
    residual_curve: list[float]
    pairs: list[int]
    components: int
    predicted_error: float
    saturated: bool
    method: str
    samples: int

    def eigen_matrix(self, component: int) -> np.ndarray:
        """Eigen-spectrum ``component`` (0-based) as the (n_o, n_i) matrix (NaN: λ_o < λ_i)."""
        return self.grid.to_matrix(self.basis[:, component])

    def mean_matrix(self) -> np.ndarray:
        return self.grid.to_matrix(self.mean)


def _key_scaled(reader, setup, captures, keys: list[float], check: Callable[[], None]
                ) -> dict[float, np.ndarray]:
    """The plan's scaled key-angle samples (float32, as the plan keeps them)."""
    grid = setup.grid
    by_angle: dict[float, list] = {}
    for capture in captures.values():
        if capture.role == "key":
            by_angle.setdefault(capture.beta_deg, []).append(capture)
    scaled: dict[float, np.ndarray] = {}
    for beta in keys:
        found = next((b for b in by_angle if abs(b - beta) < 1e-9), None)
        if found is None:
            raise BrrdfError(f"{reader.path}: the session has no captures at the key angle "
                             f"{beta:g}° (measure the key angles first)")
        mask = setup.geometry.usable(beta)
        rates = np.full((int(mask.sum()), grid.n_pairs), np.nan, np.float32)
        for capture in by_angle[found]:
            check()
            frames = [reader.read_frame(i) for i in capture.frames]
            rates[:, capture.pair] = setup.merge(frames, capture.exposures_s, mask)
        missing = np.flatnonzero(~np.isfinite(rates).any(axis=0))
        if len(missing):
            raise BrrdfError(f"{reader.path}: key angle {beta:g}° lacks {len(missing)} of its "
                             f"{grid.n_pairs} pairs (first {grid.pairs[missing[0]].tolist()} "
                             "nm): resume the measurement first")
        scaled[beta] = setup.scaled(rates, range(grid.n_pairs), beta).astype(np.float32)
    return scaled


def session_pca(reader, *, check: Callable[[], None] = _no_check) -> PcaView:
    """The PCA of a ``brrdf`` session's key angles and the pairs its plan chose.

    Raises
    ------
    BrrdfError
        Not a PCA-steered measurement, no PCA decision yet, a key angle not fully measured.
    """
    from processing.brrdf.measurement import MeasurementSetup
    from processing.brrdf.pairs import residual_curve
    from processing.brrdf.planning import MAX_AUTO_PAIRS, key_pca, pca_samples
    from processing.brrdf.reconstruct import session_captures

    plan = reader.plan
    params = plan.get("params") or {}
    if plan.get("name") != "brrdf" or params.get("mode", "pca") != "pca":
        raise BrrdfError(f"{reader.path}: not a PCA-steered BRRDF measurement (plan "
                         f"{plan.get('name')!r})")
    decision = plan.get("pca")
    if not isinstance(decision, dict) or "pairs" not in decision:
        raise BrrdfError(f"{reader.path}: the plan has not chosen its pairs yet (the key "
                         "angles are not all measured)")
    setup = MeasurementSetup.from_params(params)
    keys = [float(k) for k in params.get("key_angles_deg") or []]
    captures = session_captures(reader.frame_records, str(reader.path))
    key_scaled = _key_scaled(reader, setup, captures, keys, check)
    samples, highlight = pca_samples(setup, key_scaled, keys,
                                     float(params.get("mask_highlight_deg", 0.0)))
    pca = key_pca(samples, highlight, bool(params.get("saturate", False)))
    method = str(params.get("method", "greedy"))
    curve = decision.get("residual_curve")
    if curve is None:
        check()
        curve = residual_curve(pca, samples[::4], min(MAX_AUTO_PAIRS, setup.grid.n_pairs),
                               method=method, oversample=int(params.get("oversample", 0)))
    return PcaView(setup.grid, pca.mean, pca.basis, pca.residual_energy(),
                   [float(e) for e in curve], [int(k) for k in decision["pairs"]],
                   int(decision["components"]), float(decision.get("predicted_error", math.nan)),
                   pca.saturated, method, int(samples.shape[0]))


# -- estimates and progress -----------------------------------------------------------------------
def dry_run_estimate(spec: Mapping[str, Any]):
    """The captures and hours of the ``brrdf`` plan ``spec`` from a dry run
    (`devices.workflows.brrdf_measurement.PlanEstimate`, ``counts_estimated``): the exposures
    come from the calibration's nominal response, the pairs are not known before the key
    angles are measured (``pairs`` is empty)."""
    from devices.plans.library import list_plan, make_plan
    from devices.plans.steps import Capture
    from devices.workflows.brrdf_measurement import PlanEstimate, schedule_hours
    from processing.brrdf.grid import BispectralGrid, default_grid
    from processing.brrdf.timing import full_measurement_hours

    params = spec["params"]
    steps = list_plan(make_plan(spec))
    grid = BispectralGrid.from_dict(params["grid"]) if params.get("grid") else default_grid()
    captures = {s.metadata.get("capture") for s in steps if isinstance(s, Capture)}
    angles = params["angles_deg"]
    components = max(1, int(params.get("pairs") or 5) - int(params.get("oversample", 0)))
    return PlanEstimate([], components, len(angles) * grid.n_pairs, len(captures),
                        full_measurement_hours(angles, grid.n_pairs), schedule_hours(steps),
                        math.nan, True)


@dataclass(frozen=True)
class KeyProgress:
    """Stored captures of a measurement: the pairs of each key angle, the sparse captures."""

    key_pairs: dict[float, frozenset[int]] = field(default_factory=dict)
    sparse_captures: frozenset[int] = frozenset()


def key_progress(frame_records: list[dict[str, Any]]) -> KeyProgress:
    """What a session's frame records hold (for a resumed run's progress)."""
    keys: dict[float, set[int]] = {}
    sparse: set[int] = set()
    for record in frame_records:
        meta = record.get("metadata") or {}
        if meta.get("role") == "key":
            keys.setdefault(float(meta["beta_deg"]), set()).add(int(meta["pair"]))
        elif meta.get("role") == "sparse":
            sparse.add(int(meta["capture"]))
    return KeyProgress({beta: frozenset(p) for beta, p in keys.items()}, frozenset(sparse))


# -- reconstruction against the truth at one angle ------------------------------------------------
@dataclass(frozen=True, eq=False)
class AngleComparison:
    """The reconstructed table and the truth at the usable pixels of one turntable angle.

    ``estimate`` and ``truth`` are (N, K) over the True pixels of ``mask``; ``truth`` is None
    for a session without ground truth.
    """

    beta_deg: float
    grid: Any
    mask: np.ndarray
    estimate: np.ndarray
    truth: np.ndarray | None
    relative_rms_error: float | None
    relative_rms_error_diffuse: float | None = None

    def image(self, values: np.ndarray) -> np.ndarray:
        """(H, W) image of per-pixel ``values`` (N,), NaN off the sphere."""
        out = np.full(self.mask.shape, np.nan)
        out[self.mask] = values
        return out

    def pair_images(self, pair: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Reconstruction, truth and their difference at ``pair`` as images."""
        estimate = self.image(self.estimate[:, pair])
        if self.truth is None:
            return estimate, None, None
        truth = self.image(self.truth[:, pair])
        return estimate, truth, estimate - truth

    def strongest_fluorescence_pair(self) -> int:
        """The off-diagonal pair with the largest mean (truth if known): the most telling one."""
        values = self.truth if self.truth is not None else self.estimate
        mean = np.where(self.grid.diagonal, -np.inf, np.nanmean(values, axis=0))
        return int(np.argmax(mean))


def intermediate_angle(sparse_angles_deg: list[float], angles_deg: list[float]) -> float | None:
    """The sparse angle nearest the middle of the measured range (None without sparse ones)."""
    if not sparse_angles_deg:
        return None
    middle = 0.5 * (min(angles_deg) + max(angles_deg))
    return float(min(sparse_angles_deg, key=lambda b: (abs(b - middle), b)))


def compare_angle(params: Mapping[str, Any], table, beta_deg: float, material=None
                  ) -> AngleComparison:
    """The table looked up at the usable sphere pixels of ``beta_deg`` (the session's camera
    geometry, plan parameters ``params``) against ``material``'s truth there (if given): the
    relative RMS error over every pair, and outside the highlight (half angle beyond
    `processing.brrdf.reconstruct.HIGHLIGHT_ALPHAS` Ward roughnesses)."""
    from processing.brrdf.geometry import half_difference
    from processing.brrdf.ground_truth import true_values
    from processing.brrdf.measurement import SphereGeometry
    from processing.brrdf.pairs import relative_rms
    from processing.brrdf.reconstruct import HIGHLIGHT_ALPHAS

    geometry = SphereGeometry.from_dict(params.get("geometry") or {})
    mask = geometry.usable(beta_deg)
    angles = geometry.angles(beta_deg)
    theta_o, theta_i, phi_d = (np.asarray(a, float)[mask]
                               for a in (angles.theta_o, angles.theta_i, angles.phi_d))
    estimate = np.asarray(table.lookup(theta_o, theta_i, phi_d), np.float64)
    truth = error = diffuse = None
    if material is not None:
        truth = true_values(material, table.grid, theta_o, theta_i, phi_d)
        error = relative_rms(estimate, truth)
        theta_h, _, _ = half_difference(theta_o, theta_i, phi_d)
        rest = theta_h >= HIGHLIGHT_ALPHAS * float(material.angular.roughness)
        diffuse = relative_rms(estimate[rest], truth[rest]) if rest.any() else None
    return AngleComparison(float(beta_deg), table.grid, np.array(mask), estimate, truth, error,
                           diffuse)


# -- previews and export --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PreviewSet:
    """Sphere images (uint8 sRGB, H × W × 3) per (illuminant, representation) and each
    one's ΔE2000 to the bispectral rendering under the same illuminant ({"mean", "p95"})."""

    source: str
    illuminants: tuple[str, ...]
    representations: tuple[str, ...]
    images: dict[tuple[str, str], np.ndarray]
    delta_e: dict[tuple[str, str], dict[str, float]]


def render_previews(material, source: str, *, resolution: int = PREVIEW_RESOLUTION,
                    check: Callable[[], None] = _no_check,
                    progress: Callable[[float, str], None] | None = None) -> PreviewSet:
    """The seed's Figs. 4.13–4.16 for ``material`` (a table, a reradiation matrix or a
    goniometer material): `processing.brrdf.render.PREVIEW_ILLUMINANTS` × every
    representation.

    Raises
    ------
    BrrdfError
        A grid that does not cover the visible range, or a material that cannot be rendered.
    """
    from processing.brrdf.render import (PREVIEW_ILLUMINANTS, REPRESENTATIONS, SphereView,
                                         errors_to_bispectral, render_spheres)

    view = SphereView(resolution=(int(resolution), int(resolution)))
    images, delta_e = {}, {}
    for number, light in enumerate(PREVIEW_ILLUMINANTS):
        check()
        if progress is not None:
            progress(number / len(PREVIEW_ILLUMINANTS), f"rendering under {light}")
        renderings = render_spheres(material, light, REPRESENTATIONS, view=view)
        for name, error in errors_to_bispectral(renderings).items():
            images[light, name] = np.round(renderings[name].srgb() * 255).astype(np.uint8)
            delta_e[light, name] = error
    return PreviewSet(source, tuple(PREVIEW_ILLUMINANTS), tuple(REPRESENTATIONS), images,
                      delta_e)


EXPORT_SUFFIXES = (".bfc", ".csv")


def parse_export_angles(text: str) -> tuple[float, float, float]:
    """``"0,30,180"`` (θ_o, θ_i, φ_d in degrees) → radians, each within its range."""
    try:
        values = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise BrrdfError(f"angle {text!r}: expected three angles θ_o,θ_i,φ_d in degrees")
    for name, value, top in zip(("θ_o", "θ_i", "φ_d"), values, (90.0, 90.0, 180.0)):
        if not 0.0 <= value <= top + 1e-9:
            raise BrrdfError(f"angle {text!r}: {name} must be 0 … {top:g} degrees, got "
                             f"{value:g}")
    return tuple(math.radians(v) for v in values)  # type: ignore[return-value]


def export_matrix(table, angles_rad: tuple[float, float, float], path: str | Path,
                  *, source: str = "the BRRDF table") -> Path:
    """Write the reradiation matrix of ``table`` at (θ_o, θ_i, φ_d) as BFC or CSV (by the
    suffix), atomically — as ``ltstudio brrdf export`` does.

    Raises
    ------
    BrrdfError
        Another suffix, or the file cannot be written (nothing is left behind).
    """
    from processing.brrdf.reradiation import ReradiationMatrix, write_bfc, write_csv
    from processing.io.atomic import WriteError, check_writable

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in EXPORT_SUFFIXES:
        raise BrrdfError(f"{path.name}: the export must end in .BFC or .csv")
    try:
        check_writable(path)
        theta_o, theta_i, phi_d = angles_rad
        values = np.asarray(table.lookup(theta_o, theta_i, phi_d), dtype=np.float64)
        degrees = [round(math.degrees(a), 6) for a in angles_rad]
        note = (f"exported from {source} at theta_o={degrees[0]:g}, theta_i={degrees[1]:g}, "
                f"phi_d={degrees[2]:g} deg")
        matrix = ReradiationMatrix.from_pairs(table.grid, values.reshape(-1), comments=(note,),
                                              source=str(path))
        return (write_bfc if suffix == ".bfc" else write_csv)(path, matrix)
    except WriteError as exc:
        raise BrrdfError(str(exc)) from None


# -- the whole reconstruction ---------------------------------------------------------------------
@dataclass
class ReconstructionOutcome:
    """What `reconstruct_measurement` gives the view."""

    reconstruction: Any                  # processing.brrdf.reconstruct.Reconstruction
    table_path: Path | None
    table_error: str | None
    pca: Any                             # brrdf_results.PcaView or None
    comparison: Any                      # brrdf_results.AngleComparison or None
    params: dict[str, Any] = field(default_factory=dict)
    material: Any = None
    reciprocity: Any = None


def reconstruct_measurement(path: Path, bins: int, control) -> ReconstructionOutcome:
    """``brrdf reconstruct`` of a complete session (on a worker), with the PCA of its key
    angles, the table written as ``BRRDF.zarr`` in the session, the reciprocity check and the
    table against the ground truth at an intermediate angle (simulated sessions)."""
    from processing.brrdf.ground_truth import material_from_attributes
    from processing.brrdf.reciprocity import reciprocity_check
    from processing.brrdf.reconstruct import reconstruct_session
    from processing.brrdf.store import write_brrdf
    from processing.io.session import open_session

    reader = open_session(path)
    if not reader.complete:
        raise BrrdfError(f"{path}: the measurement is not complete ({reader.frames_written} "
                         "frames): resume it first")
    params = reader.plan.get("params") or {}
    pca = None
    if params.get("mode", "pca") == "pca":
        control.progress(0.0, "PCA of the key angles")
        pca = session_pca(reader, check=control.raise_if_cancelled)
    result = reconstruct_session(
        reader, bins=(int(bins),) * 3, check=control.raise_if_cancelled,
        progress=lambda f, t: control.progress(0.1 + 0.8 * f, t))
    control.raise_if_cancelled()
    table_path, table_error = path / TABLE_NAME, None
    try:
        write_brrdf(table_path, result.table)
    except BrrdfError as exc:
        table_path, table_error = None, str(exc)
    try:
        reciprocity = reciprocity_check(
            result.table, min_half_angle_rad=math.radians(RECIPROCITY_MIN_HALF_DEG))
    except BrrdfError:
        reciprocity = None                  # too few bins with samples on both sides
    truth = reader.attributes.get("ground_truth")
    material = material_from_attributes(truth) if truth else None
    candidates = result.sparse_angles_deg or [float(a) for a in params.get("angles_deg", [])]
    beta = intermediate_angle(candidates, [float(a) for a in params.get("angles_deg", [])]
                              or candidates)
    control.progress(0.95, "the reconstruction against the truth")
    comparison = (compare_angle(params, result.table, beta, material)
                  if beta is not None else None)
    return ReconstructionOutcome(result, table_path, table_error, pca, comparison,
                                 dict(params), material, reciprocity)
