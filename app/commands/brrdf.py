"""``ltstudio brrdf …``: the bispectral BRRDF headless (seed ch. 4).

``brrdf plan`` and ``brrdf reconstruct`` are in `app.commands._brrdf_measurement`.

``brrdf render`` draws the sample sphere of a measured BRRDF (``BRRDF.zarr``) or of one
reradiation matrix (a BFC or CSV file, Lambertian) under an illuminant in one of the
representations of seed §4.6.2 and says how far it is from the full bispectral rendering
(ΔE2000); ``brrdf export`` writes the reradiation matrix of one angle of a table as BFC or
CSV, for renderers that take Donaldson matrices.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from app.commands import CommandError, emit
from app.commands._arguments import (add_subcommands, finish_command, parse_degrees,
                                     parse_resolution)

DEFAULT_BETA_DEG = 45.0
MATRIX_SUFFIXES = (".bfc", ".csv", ".txt")
EXPORT_SUFFIXES = (".bfc", ".csv")


def register(subparsers) -> None:
    from app.commands._brrdf_measurement import add_plan, add_reconstruct

    sub = add_subcommands(subparsers, "brrdf", "bispectral BRRDF: plan, reconstruct, render "
                                               "previews, export reradiation matrices")
    add_plan(sub)
    add_reconstruct(sub)
    _add_render(sub)
    _add_export(sub)


def _add_render(sub) -> None:
    # The names are checked by processing.brrdf.render and .colour when the command runs:
    # importing them here would load colour-science on every start of ltstudio.
    render = sub.add_parser("render", help="the sample sphere under an illuminant, in one "
                                           "representation, with its ΔE2000 to the bispectral")
    render.add_argument("material", type=Path, metavar="BRRDF.zarr|FILE.BFC",
                        help="a BRRDF table, or a reradiation matrix (BFC or CSV) rendered as "
                             "a Lambertian material")
    render.add_argument("--illuminant", required=True, metavar="NAME",
                        help="D65, A, F11, blackbody:KELVIN (e.g. blackbody:5600) or led:NM "
                             "(e.g. led:400)")
    render.add_argument("--representation", required=True, metavar="NAME",
                        help="bispectral, spectral, rgbxrgb (the seed's RGB×RGB), "
                             "rgbxrgb-reduced (Fichet et al. 2024) or rgb")
    render.add_argument("--out", type=Path, required=True, metavar="IMAGE.png")
    render.add_argument("--beta", type=float, default=DEFAULT_BETA_DEG, metavar="DEG",
                        help=f"turntable angle light–sphere–camera (default "
                             f"{DEFAULT_BETA_DEG:g}°)")
    render.add_argument("--resolution", default="256x256", metavar="WxH",
                        help="image size (default 256x256)")
    finish_command(render, brrdf_render)


def _add_export(sub) -> None:
    export = sub.add_parser("export", help="the reradiation matrix of one angle of a BRRDF "
                                           "table, as BFC or CSV")
    export.add_argument("table", type=Path, metavar="BRRDF.zarr")
    export.add_argument("--angle", required=True, metavar="θ_o,θ_i,φ_d",
                        help="the angles in degrees: θ_o, θ_i in 0…90, φ_d in 0…180")
    export.add_argument("--out", type=Path, required=True, metavar="FILE.BFC|FILE.csv")
    finish_command(export, brrdf_export)


def _load_table(path: Path):
    from processing.brrdf.store import read_brrdf

    return read_brrdf(path)


def _is_table(path: Path) -> bool:
    return path.suffix.lower() == ".zarr" or path.is_dir()


def _load_material(path: Path):
    """A BRRDF table (a ``.zarr`` folder) or a reradiation matrix (BFC, CSV)."""
    from processing.brrdf.reradiation import read_matrix

    if _is_table(path):
        return _load_table(path)
    if path.suffix.lower() in MATRIX_SUFFIXES:
        return read_matrix(path)
    raise CommandError(f"{path}: expected a BRRDF table (BRRDF.zarr) or a reradiation matrix "
                       f"(.BFC or .csv)")


def brrdf_render(args: argparse.Namespace) -> int:
    from processing.brrdf import colour
    from processing.brrdf.errors import BrrdfError
    from processing.brrdf.render import (BISPECTRAL, REPRESENTATIONS, SphereView,
                                         check_renderable, delta_e2000_to_bispectral, mean_srgb,
                                         render_spheres, write_png)
    from processing.io.atomic import WriteError, check_writable

    if args.representation not in REPRESENTATIONS:
        raise CommandError(f"--representation {args.representation!r}: expected one of "
                           f"{', '.join(REPRESENTATIONS)}")
    if args.out.suffix.lower() != ".png":
        raise CommandError(f"--out must end in .png, got {args.out.name}")
    if not (math.isfinite(args.beta) and 0.0 <= args.beta <= 180.0):
        raise CommandError(f"--beta must be 0 … 180 degrees, got {args.beta!r}")
    resolution = parse_resolution(args.resolution)
    try:
        light = colour.illuminant(args.illuminant)
        check_writable(args.out)
        material = _load_material(args.material)
        if hasattr(material, "lookup"):               # a table: its grid is what it is
            check_renderable(material.grid, what=str(args.material))
        view = SphereView(beta_rad=math.radians(args.beta), resolution=resolution)
        wanted = tuple(dict.fromkeys((BISPECTRAL, args.representation)))
        renderings = render_spheres(material, light, wanted, view=view)
        shown = renderings[args.representation]
        data: dict[str, Any] = {
            "mean_srgb": mean_srgb(shown),
            "delta_e2000_to_bispectral": delta_e2000_to_bispectral(shown,
                                                                   renderings[BISPECTRAL]),
        }
        write_png(args.out, shown)
    except (BrrdfError, WriteError) as exc:
        raise CommandError(str(exc)) from None
    emit(data, args.json, lambda d: (
        f"{args.out}: {args.representation} under {light.name}, mean sRGB "
        f"{', '.join(f'{v:.3f}' for v in d['mean_srgb'])}; ΔE2000 to bispectral mean "
        f"{d['delta_e2000_to_bispectral']['mean']:.2f}, p95 "
        f"{d['delta_e2000_to_bispectral']['p95']:.2f}"))
    return 0


def _export_angles(text: str) -> tuple[float, float, float]:
    radians = parse_degrees(text, "--angle")
    if len(radians) != 3:
        raise CommandError(f"--angle {text!r}: expected three angles θ_o,θ_i,φ_d in degrees")
    theta_o, theta_i, phi_d = radians
    for name, value, top in (("θ_o", theta_o, 90.0), ("θ_i", theta_i, 90.0),
                             ("φ_d", phi_d, 180.0)):
        if not 0.0 <= math.degrees(value) <= top + 1e-9:
            raise CommandError(f"--angle {text!r}: {name} must be 0 … {top:g} degrees, got "
                               f"{math.degrees(value):g}")
    return theta_o, theta_i, phi_d


def brrdf_export(args: argparse.Namespace) -> int:
    import numpy as np

    from processing.brrdf.errors import BrrdfError
    from processing.brrdf.reradiation import ReradiationMatrix, write_bfc, write_csv
    from processing.io.atomic import WriteError, check_writable

    suffix = args.out.suffix.lower()
    if suffix not in EXPORT_SUFFIXES:
        raise CommandError(f"--out must end in .BFC or .csv, got {args.out.name}")
    theta_o, theta_i, phi_d = _export_angles(args.angle)
    if not _is_table(args.table):
        raise CommandError(f"{args.table}: expected a BRRDF table (BRRDF.zarr)")
    try:
        check_writable(args.out)
        table = _load_table(args.table)
        values = np.asarray(table.lookup(theta_o, theta_i, phi_d), dtype=np.float64)
        degrees = [round(math.degrees(a), 6) for a in (theta_o, theta_i, phi_d)]
        note = (f"exported from {args.table.name} at theta_o={degrees[0]:g}, "
                f"theta_i={degrees[1]:g}, phi_d={degrees[2]:g} deg")
        matrix = ReradiationMatrix.from_pairs(table.grid, values.reshape(-1), comments=(note,),
                                              source=str(args.out))
        (write_bfc if suffix == ".bfc" else write_csv)(args.out, matrix)
    except (BrrdfError, WriteError) as exc:
        raise CommandError(str(exc)) from None
    data = {"out": str(args.out), "angle_deg": degrees,
            "emission_nm": [float(matrix.emission_nm[0]), float(matrix.emission_nm[-1])],
            "excitation_nm": [float(matrix.excitation_nm[0]), float(matrix.excitation_nm[-1])],
            "pairs": int(table.grid.n_pairs)}
    emit(data, args.json, _export_text)
    return 0


def _export_text(data: dict[str, Any]) -> str:
    def span(nm: list[float]) -> str:
        return f"{nm[0]:g}–{nm[1]:g} nm"

    angles = ", ".join(f"{v:g}" for v in data["angle_deg"])
    return (f"{data['out']}: reradiation matrix at θ_o, θ_i, φ_d = {angles}°, "
            f"λ_o {span(data['emission_nm'])}, λ_i {span(data['excitation_nm'])}")
