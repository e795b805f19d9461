"""Bispectral BRRDF of fluorescent materials (seed ch. 4): data model, planning, rendering.

Data model (pure functions, no Qt, no devices):

- `grid` — the wavelength pairs (λ_o, λ_i), λ_o ≥ λ_i (`BispectralGrid`, `default_grid`);
- `reradiation` — Donaldson matrices: BFC-450 and CSV files, `resample` onto a grid;
- `geometry` — per-pixel (θ_o, θ_i, φ_d) of the goniometer's sphere (`sphere_angles`);
- `table` — the binned, diffusion-filled, interpolated BRRDF (`BrrdfTable`);
- `store` — ``BRRDF.zarr`` files (`write_brrdf`, `read_brrdf`);
- `calibration` — Spectralon scaling with crosstalk, crosstalk correction, HDR merge;
- `reciprocity` — the geometric validation figure;
- `errors` — `BrrdfError`, the one error type.
"""
