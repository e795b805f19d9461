"""Reradiation matrices: the real BFC files, exact round trips, resampling against analytic
band integrals, and one-line refusals of bad files."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.special import erf

from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import BispectralGrid, default_grid
from processing.brrdf.reradiation import (ReradiationMatrix, bfc_text, format_number, read_bfc,
                                          read_csv, read_matrix, resample, write_bfc, write_csv,
                                          write_matrix)
from tests.hostile import mutated, read_damaged

NAMES = ("CIBA12", "HERPIORA", "POLGREE", "TEXTYELL")
REPO = Path(__file__).resolve().parents[3]
#: The shipped copies (hypothesis tests cannot take the function-scoped ``shared_dir``).
MATERIALS = REPO / "resources" / "materials"


def bfc_files(shared_dir: Path) -> list[Path]:
    return [shared_dir / "data" / "bispectral" / f"{name}.BFC" for name in NAMES]


# -- the real files ------------------------------------------------------------------------------
def test_the_real_files_read_as_the_readme_describes(shared_dir):
    matrices = [read_bfc(path) for path in bfc_files(shared_dir)]
    for matrix in matrices:
        assert matrix.values.shape == (41, 49)
        assert matrix.emission_nm.tolist() == list(range(380, 781, 10))
        assert matrix.excitation_nm.tolist() == list(range(300, 781, 10))
        assert matrix.diagonal_nm.tolist() == list(range(380, 781, 10))
        assert matrix.preamble == ("VEC_01\t5167",)
    ciba = matrices[0]
    # hand-read from the file: row 380, the 9th value (λ_i = 380) and the first (λ_i = 300)
    assert ciba.values[0, 8] == 0.0764103 and ciba.values[0, 0] == 0.000401615
    assert ciba.reflectance[-1] == 0.847186                         # the last value of row 780
    assert ciba.comments[:2] == ("ciba12.BFC", "Ciba plastic white # 12")
    assert [m.name for m in matrices] == ["Ciba plastic white # 12", "Hercules Pigments Orange",
                                          "green", "textile_yellow"]
    # the brightener: UV in (λ_i ≤ 390 nm), blue out (430–450 nm) — far above the noise
    uv_to_blue = ciba.values[(ciba.emission_nm >= 430) & (ciba.emission_nm <= 450)][
        :, (ciba.excitation_nm >= 340) & (ciba.excitation_nm <= 390)]
    assert uv_to_blue.max() > 0.05
    assert any(m.values.min() < 0 for m in matrices)                # noise, kept as read


def test_the_shipped_materials_are_the_shared_files(shared_dir):
    folder = REPO / "resources" / "materials"
    for path in bfc_files(shared_dir):
        assert (folder / path.name).read_bytes() == path.read_bytes()
    assert (folder / "LICENCE").read_bytes() == (shared_dir / "data" / "bispectral"
                                                 / "LICENCE").read_bytes()
    assert "afichet/fluorescence-rgb" in (folder / "README.md").read_text(encoding="utf-8")


def test_bfc_read_write_read_is_exact_and_gives_the_same_bytes(shared_dir, tmp_path):
    for path in bfc_files(shared_dir):
        matrix = read_bfc(path)
        out = write_bfc(tmp_path / path.name, matrix)
        assert out.read_bytes() == path.read_bytes()                # formatting, CRLF, EOD
        again = read_bfc(out)
        assert again == matrix
        assert again.values.tobytes() == matrix.values.tobytes()    # bit for bit
        assert again.comments == matrix.comments


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.float64, st.tuples(st.integers(2, 4), st.integers(1, 5)), elements=finite))
def test_any_doubles_survive_bfc_and_csv_bit_for_bit(module_tmp_path, values):
    emission = 400.0 + 2.5 * np.arange(values.shape[0])
    excitation = 395.0 + 2.5 * np.arange(values.shape[1])
    matrix = ReradiationMatrix(emission, excitation, values, comments=("a; comment", "µ"))
    for name, write, read in (("m.bfc", write_bfc, read_bfc), ("m.csv", write_csv, read_csv)):
        again = read(write(module_tmp_path / name, matrix))
        assert again.values.tobytes() == matrix.values.tobytes()
        assert np.array_equal(again.emission_nm, emission)
        assert np.array_equal(again.excitation_nm, excitation)
        assert again.comments == matrix.comments


def test_number_format_is_the_labsphere_one_when_it_round_trips():
    assert format_number(0.000401615) == "0.000401615"
    assert format_number(2.28435e-05) == "2.28435e-05"
    assert format_number(380.0) == "380"
    assert format_number(0.1 + 0.2) == "0.30000000000000004"
    assert float(format_number(np.pi)) == np.pi


def test_csv_with_semicolons_comments_and_a_named_corner(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("# measured by hand\n\nλo\\λi;400;420\n400;0.5;\n420;0.01;0.6\n"
                    .replace(";\n", ";0\n"), encoding="utf-8")
    matrix = read_csv(path)
    assert matrix.comments == ("measured by hand",)
    assert matrix.values.tolist() == [[0.5, 0.0], [0.01, 0.6]]
    assert read_matrix(path) == matrix
    assert read_matrix(write_matrix(tmp_path / "m.bfc", matrix)) == matrix


# -- resampling ----------------------------------------------------------------------------------
def test_resampling_onto_the_own_grid_is_the_identity(shared_dir):
    for path in bfc_files(shared_dir):
        matrix = read_bfc(path)
        values = resample(matrix, matrix.grid)
        lower = matrix.grid.from_matrix(matrix.values)
        assert values.tobytes() == lower.tobytes()


def _fine_matrix(reflectance, fluorescence_density, step=1.0):
    """A matrix on a fine grid: reflectance on the diagonal, fluorescence cells = density ×
    the excitation step (the midpoint rule of the band integral), zero above the diagonal.
    Its cells are centred on half-nm, so the target bands' edges (whole nm) fall on cell edges
    and the midpoint rule is all the difference to the analytic integral."""
    axis = np.arange(300.5, 800.0, step)
    lo, li = np.meshgrid(axis, axis, indexing="ij")
    values = np.where(li < lo, fluorescence_density(lo, li) * step, 0.0)
    values[np.arange(axis.size), np.arange(axis.size)] = reflectance(axis)
    return ReradiationMatrix(axis, axis, values)


def _gaussian_band_integral(centre, sigma, low, high):
    return sigma * np.sqrt(np.pi / 2) * (erf((high - centre) / (np.sqrt(2) * sigma))
                                         - erf((low - centre) / (np.sqrt(2) * sigma)))


@pytest.mark.parametrize("grid", [default_grid(), BispectralGrid.regular((350, 700), (400, 700),
                                                                         10),
                                  BispectralGrid([380, 410, 470, 500], [400, 450, 520, 600])])
def test_fluorescence_is_band_integrated_and_the_diagonal_is_the_reflectance_curve(grid):
    amplitude, (mo, so), (mi, si) = 0.004, (540.0, 25.0), (460.0, 30.0)

    def density(lo, li):
        return amplitude * np.exp(-0.5 * ((lo - mo) / so) ** 2 - 0.5 * ((li - mi) / si) ** 2)

    def reflectance(lam):
        return 0.5 + 0.3 * np.sin(lam / 50.0)

    values = resample(_fine_matrix(reflectance, density), grid)
    # truth: (1/W_o) ∫_O ∫_I F dλ_i dλ_o (separable Gaussians, analytic), bands half-way
    eo, ei = grid.emission_edges_nm, grid.excitation_edges_nm
    for k, (lo, li) in enumerate(grid.pairs):
        if grid.diagonal[k]:
            assert values[k] == pytest.approx(reflectance(lo), rel=1e-4)   # interpolated
            continue
        o = int(np.searchsorted(grid.emission_nm, lo))
        i = int(np.searchsorted(grid.excitation_nm, li))
        if ei[i + 1] > eo[o]:
            continue            # bands overlap (uneven grid): part of the cell is in-band
        truth = (amplitude * _gaussian_band_integral(mo, so, eo[o], eo[o + 1])
                 * _gaussian_band_integral(mi, si, ei[i], ei[i + 1]) / (eo[o + 1] - eo[o]))
        assert values[k] == pytest.approx(truth, rel=1e-3, abs=1e-7)


def test_the_diagonal_is_never_smeared_into_fluorescence_nor_back():
    grid = default_grid()
    reflector = _fine_matrix(lambda lam: 0.9 + 0 * lam, lambda lo, li: 0 * lo)
    values = resample(reflector, grid)
    assert np.all(values[~grid.diagonal] == 0.0)
    assert values[grid.diagonal] == pytest.approx(0.9, rel=1e-12)
    glow = _fine_matrix(lambda lam: 0 * lam, lambda lo, li: 0.01 + 0 * lo)
    values = resample(glow, grid)
    assert np.all(values[grid.diagonal] == 0.0)
    # a flat density 0.01/nm integrated over a 20 nm excitation band
    assert values[~grid.diagonal] == pytest.approx(0.2, rel=1e-12)


def test_partial_band_overlaps_are_weighted_by_hand():
    # 10 nm cells onto 20 nm bands: the 20 nm band at 440 nm is [430, 450], half of the cells at
    # 430 and 450 and all of the one at 440 — summed over excitation (½, 1, ½), averaged over
    # emission (¼, ½, ¼)
    axis = np.arange(380.0, 521.0, 10.0)
    rng = np.random.default_rng(4)
    values = np.tril(rng.uniform(0.0, 1.0, (axis.size, axis.size)))
    matrix = ReradiationMatrix(axis, axis, values)
    grid = BispectralGrid([400, 420, 440], [420, 440, 460])
    row = {430: 0.25, 440: 0.5, 450: 0.25}
    column = {390: 0.5, 400: 1.0, 410: 0.5}
    expected = sum(wo * wi * values[int((lo - 380) // 10), int((li - 380) // 10)]
                   for lo, wo in row.items() for li, wi in column.items())
    assert resample(matrix, grid)[grid.index(440, 400)] == pytest.approx(expected, rel=1e-13)
    # the band at 440 nm excited at 440 nm is the diagonal: the reflectance curve, not a sum
    assert resample(matrix, grid)[grid.index(440, 440)] == values[6, 6]


def test_the_upper_triangle_noise_is_ignored_and_negatives_are_kept_or_clipped(shared_dir):
    matrix = read_bfc(bfc_files(shared_dir)[3])
    grid = default_grid()
    values = resample(matrix, grid)
    noisy = matrix.values.copy()
    upper = matrix.excitation_nm[None, :] > matrix.emission_nm[:, None]
    noisy[upper] += 5.0
    assert np.array_equal(resample(ReradiationMatrix(matrix.emission_nm, matrix.excitation_nm,
                                                     noisy), grid), values)
    assert values.min() < 0                                         # TEXTYELL's noise
    clipped = resample(matrix, grid, clip_negative=True)
    assert clipped.min() == 0.0
    assert np.array_equal(clipped, np.clip(values, 0, None))


def test_a_matrix_that_does_not_cover_the_grid_is_refused(shared_dir):
    matrix = read_bfc(bfc_files(shared_dir)[0])
    with pytest.raises(BrrdfError, match=r"CIBA12.BFC: covers λ_o 375–785 nm, λ_i 295–785 nm; "
                                         r"the grid needs λ_o 370–790 nm"):
        resample(matrix, BispectralGrid.regular((300, 780), (380, 780), 20))
    narrow = ReradiationMatrix(matrix.emission_nm[10:], matrix.excitation_nm, matrix.values[10:])
    with pytest.raises(BrrdfError, match="covers λ_o 475–785 nm"):
        resample(narrow, default_grid())


# -- bad files -----------------------------------------------------------------------------------
def _lines(shared_dir: Path) -> list[str]:
    return bfc_files(shared_dir)[0].read_bytes().decode("ascii").split("\r\n")


def _set_field(lines: list[str], line: int, field: int, text: str) -> None:
    fields = lines[line].split("\t")
    fields[field] = text
    lines[line] = "\t".join(fields)


def _edit(shared_dir, edit) -> str:
    lines = _lines(shared_dir)
    edit(lines)
    return "\r\n".join(lines)


@pytest.mark.parametrize("edit, message", [
    (lambda l: l.__setitem__(1, "BFC-451 Matrix File"), "no 'BFC-450 Matrix File' line at the top; "
                                                       "line 1 is 'VEC_01"),
    (lambda l: l.__setitem__(10, "380\t780\t10\t49\t300"), "line 11: expected the range line"),
    (lambda l: l.__setitem__(10, "380\t785\t10\t49\t300\t10"), "line 11: the emission range"),
    (lambda l: l.__setitem__(10, "380\t780\t10\t49.5\t300\t10"), "line 11, excitation count"),
    (lambda l: l.__setitem__(10, "380\t780\t10\t49\t300\t0"), "line 11: the excitation step"),
    (lambda l: l.__setitem__(10, "380\t780\tten\t49\t300\t10"), "line 11, emission step: 'ten'"),
    (lambda l: l.__setitem__(11, l[11].replace("\t310\t", "\t311\t")),
     "line 12, field 3: excitation 311 nm, the range line gives 310 nm"),
    (lambda l: l.__setitem__(11, l[11].replace("r:c:", "rc")), "line 12: expected the 'r:c:'"),
    (lambda l: l.__setitem__(15, l[15].replace("410\t", "415\t", 1)),
     "line 16, field 1: emission 415 nm, expected 410 nm"),
    (lambda l: l.__setitem__(15, l[15].rsplit("\t", 1)[0]),
     r"line 16 \(emission 410 nm\): 48 values, expected 49"),
    (lambda l: l.__setitem__(20, l[20].replace("\t", "\tnan", 1)), "line 21, field 2: 'nan"),
    (lambda l: _set_field(l, 20, 1, "1e999"), "line 21, field 2: '1e999' is too large"),
    (lambda l: _set_field(l, 20, 5, "0x1F"), "line 21, field 6: '0x1F' is not a number"),
    (lambda l: _set_field(l, 30, 49, "1,5"), "line 31, field 50: '1,5' is not a number"),
    (lambda l: l.__delitem__(slice(40, None)), r"truncated: 28 of 41 emission rows before the end"),
    (lambda l: l.__delitem__(slice(53, None)), "expected 'EOD' after the 41 rows, the file ends"),
    (lambda l: l.__setitem__(54, "780\t1"), "line 55: unexpected text after 'EOD'"),
    (lambda l: l.insert(53, l[52]), "expected 'EOD' after the 41 rows, line 54 is '780"),
    (lambda l: l.__delitem__(slice(11, None)), "truncated: no 'r:c:' line"),
])
def test_damaged_bfc_files_are_refused_naming_line_and_field(shared_dir, tmp_path, edit, message):
    path = tmp_path / "bad.BFC"
    path.write_bytes(_edit(shared_dir, edit).encode("ascii"))
    with pytest.raises(BrrdfError, match=message) as info:
        read_bfc(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


BFC, CSV = ("bad.BFC", read_bfc), ("bad.csv", read_csv)


@pytest.mark.parametrize("file, content, message", [
    (BFC, b"", "empty file"),
    (BFC, b"  \r\n\r\n", "only white space"),
    (BFC, b"\x89PNG\r\n\x1a\n" + bytes(100), "a PNG image"),
    (BFC, b"\x80\x04\x95" + bytes(30), "a Python pickle"),
    (BFC, b"BFC-450 Matrix File\r\n\x00\x01", "binary data"),
    (BFC, b"x,y\n1,2\n", "no 'BFC-450 Matrix File' line"),
    (BFC, b'{"emission_nm": [400]}', "no 'BFC-450 Matrix File' line"),
    (CSV, b"# only a comment\n", "only comments"),
    (CSV, b"400 420\n", "header row"),
    (CSV, b"x,400,420\n", "no emission rows"),
    (CSV, b"x,400,420\n400,0.5\n", "line 2: 1 values, the header has 2"),
    (CSV, b"x,400,abc\n400,0.5,0\n", "line 1, column 3 \\(excitation\\): 'abc'"),
    (CSV, b"x,420,400\n420,0.5,0\n", "must increase strictly"),
    (CSV, b"x,400,420\n400,0.5,inf\n", "line 2, column 3: 'inf'"),
])
def test_wrong_kinds_of_file_and_damaged_csv_files_are_refused(tmp_path, file, content,
                                                                message):
    name, read = file
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(BrrdfError, match=message) as info:
        read(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


def test_missing_files_and_folders_are_refused(tmp_path):
    with pytest.raises(BrrdfError, match="not found"):
        read_bfc(tmp_path / "none.BFC")
    with pytest.raises(BrrdfError, match="is a folder"):
        read_csv(tmp_path)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_any_damaged_bfc_is_read_or_refused(module_tmp_path, data):
    original = (MATERIALS / "TEXTYELL.BFC").read_bytes()
    damaged = data.draw(mutated(original))
    matrix = read_damaged(read_bfc, module_tmp_path / "damaged.BFC", damaged, BrrdfError)
    if matrix is not None:
        assert np.all(np.isfinite(matrix.values))


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_any_damaged_csv_is_read_or_refused(module_tmp_path, data):
    matrix = read_bfc(MATERIALS / "HERPIORA.BFC")
    original = (module_tmp_path / "original.csv")
    write_csv(original, matrix)
    damaged = data.draw(mutated(original.read_bytes()))
    read_damaged(read_csv, module_tmp_path / "damaged.csv", damaged, BrrdfError)


# -- writing -------------------------------------------------------------------------------------
def test_bfc_needs_even_wavelengths_and_writes_nothing_when_it_cannot(tmp_path):
    matrix = ReradiationMatrix([400, 410, 430], [400, 410], np.eye(3, 2))
    with pytest.raises(BrrdfError, match="evenly spaced wavelengths; emission_nm"):
        write_bfc(tmp_path / "uneven.BFC", matrix)
    assert list(tmp_path.iterdir()) == []
    write_csv(tmp_path / "uneven.csv", matrix)                      # CSV takes any axes
    assert read_csv(tmp_path / "uneven.csv") == matrix


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_an_unwritable_target_is_one_line_and_leaves_nothing(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(BrrdfError, match="cannot write"):
            write_bfc(folder / "m.BFC", ReradiationMatrix([400, 410], [400, 410], np.eye(2)))
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o700)


def test_a_target_under_proc_is_one_line():
    with pytest.raises(BrrdfError, match=r"^/proc/m.BFC: cannot write"):
        write_bfc("/proc/m.BFC", ReradiationMatrix([400, 410], [400, 410], np.eye(2)))


def test_a_path_under_a_file_is_refused(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(BrrdfError, match="is a file, not a folder"):
        write_csv(tmp_path / "file" / "m.csv", ReradiationMatrix([400, 410], [400], [[1], [0]]))


def test_bfc_text_is_crlf_with_the_trailing_tab_of_the_header():
    text = bfc_text(ReradiationMatrix([400, 410], [390, 400, 410], np.eye(2, 3), comments=("x",)))
    assert text.split("\r\n")[:5] == ["VEC_01\t5167", "BFC-450 Matrix File", ";x",
                                      "400\t410\t10\t3\t390\t10", "r:c:\t390\t400\t410\t"]
    assert text.endswith("EOD\r\n")


@pytest.mark.parametrize("kwargs, message", [
    (dict(emission_nm=[400, 410], excitation_nm=[400], values=np.zeros((2, 2))), "shape"),
    (dict(emission_nm=[400, 410], excitation_nm=[400], values=[[1], [np.inf]]), "finite"),
    (dict(emission_nm=[410, 400], excitation_nm=[400], values=[[1], [0]]), "increase"),
    (dict(emission_nm=[400], excitation_nm=[400, 410], values=[[1, 0]], comments=("a\nb",)),
     "single lines"),
])
def test_bad_matrices_are_refused(kwargs, message):
    with pytest.raises(BrrdfError, match=message):
        ReradiationMatrix(**kwargs)
