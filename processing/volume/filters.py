"""Steps 1–4 of the volume pipeline (seed §3.6.2, Fig. 3.16), in space-time ``(t, v, u)``.

The space-time occupancy is stored as ``uint8`` (255 = object): 1/255 resolution of the grey
value is ≪ the sub-pixel accuracy it carries. Every function works on blocks of frames, so
the same code runs on a numpy stack and, block by block, on one in a Zarr store.

Soft values: the binary segmentation (I < threshold · reference) decides object or liquid,
but an edge pixel half covered by the object has I ≈ ref / 2; the grey occupancy
``1 − I / ref`` (clipped to [0, 1]) keeps that sub-pixel (and, across sheets, sub-sheet)
position. The stored value is the grey occupancy wherever the binary filters (steps 2–4) kept
the pixel's class, the filtered binary value (0 or 1) where they changed it, and the diffused
value in the voxels that step 3 marked invalid.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from processing.volume.params import VolumeError, VolumeParams

#: Stored occupancy of the object (liquid is 0).
FULL = 255
#: Slice-wise four-connectivity for 3D label calls on blocks of frames.
_SLICE_FOUR = np.zeros((3, 3, 3), bool)
_SLICE_FOUR[1] = ndimage.generate_binary_structure(2, 1)


def frame_levels(block: np.ndarray, threshold_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the bright level of the sheet (95th percentile of a subsample) and the
    number of pixels darker than ``threshold_fraction`` of it."""
    block = np.asarray(block, dtype=np.float32)
    level = np.percentile(block[:, ::4, ::4].reshape(len(block), -1), 95, axis=1)
    dark = (block < threshold_fraction * level[:, None, None]).sum(axis=(1, 2))
    return level.astype(np.float64), dark.astype(np.int64)


def obstructed_range(dark: np.ndarray, pixels: int, params: VolumeParams,
                     name: str = "the sweep") -> tuple[int, int]:
    """(first, last) frame whose sheet hits the object; the frames before and after are the
    references. Raises `VolumeError` for a sweep without reference frames on either side."""
    dark = np.asarray(dark)
    hit = dark > dark.min() + params.reference_tolerance * pixels
    if not hit.any():
        raise VolumeError(f"{name}: no frame shows an object (every sheet is unobstructed)")
    first, last = int(np.argmax(hit)), int(len(hit) - 1 - np.argmax(hit[::-1]))
    gap = params.reference_gap_frames
    first, last = max(0, first - gap), min(len(hit) - 1, last + gap)
    if first == 0 and last == len(hit) - 1:
        raise VolumeError(f"{name}: no reference frames — every sheet hits the object "
                          "(sweep past the object on both sides)")
    if first == 0 or last == len(hit) - 1:
        which = "first" if first == 0 else "last"
        raise VolumeError(f"{name}: the object reaches the {which} sheet of the sweep "
                          "(larger than the swept volume: no reference frame on that side)")
    return first, last


def check_reference(frame: np.ndarray, t: int, params: VolumeParams,
                    name: str = "the sweep") -> None:
    """Refuse a reference frame that shows the object: a dark region (below
    ``threshold_fraction`` of the sheet's level) enclosed by lit liquid, of at least
    ``min_region_px`` pixels. (Reference frames are found relative to the frame with the
    fewest dark pixels; when every sheet hits the object, the least obstructed ones would be
    taken and the object silently cut.)"""
    frame = np.asarray(frame, np.float32)
    level = np.percentile(frame[::4, ::4], 95)
    lit = frame >= params.threshold_fraction * level
    enclosed = ndimage.binary_fill_holes(lit) & ~lit
    dark = int(enclosed.sum())
    if dark >= max(1, params.min_region_px):
        raise VolumeError(f"{name}: no reference frames — frame {t}, the least obstructed "
                          f"on its side, shows the object ({dark} dark px inside the lit "
                          "sheet): the object fills the sweep (sweep past it on both sides)")


@dataclass(frozen=True)
class References:
    """The median-filtered reference sheets before and after the object, and where the
    sheet lights the image at all."""

    before: np.ndarray        # (V, U) float32, frame first − 1
    after: np.ndarray         # (V, U) float32, frame last + 1
    first: int
    last: int
    lit: np.ndarray           # (V, U) bool
    #: I / reference inside the object (ambient light, long-pass leak, dark current: the
    #: object is not black); the grey occupancy runs from the reference (0) to it (1)
    object_ratio: float = 0.0

    def at(self, t: np.ndarray) -> np.ndarray:
        """Reference images of frames ``t``, interpolated linearly in t, ``(len(t), V, U)``."""
        w = (np.asarray(t, np.float32) - (self.first - 1)) / float(self.last - self.first + 2)
        w = w[:, None, None]
        return (1 - w) * self.before[None] + w * self.after[None]


def make_references(before: np.ndarray, after: np.ndarray, first: int, last: int,
                    params: VolumeParams) -> References:
    """References from the raw frames ``first − 1`` and ``last + 1`` (median filtered)."""
    size = params.reference_median_px
    filtered = [ndimage.median_filter(np.asarray(f, np.float32), size=size, mode="nearest")
                for f in (before, after)]
    lit = np.zeros(filtered[0].shape, bool)
    for image in filtered:
        lit |= image > params.lit_fraction * np.percentile(image[::4, ::4], 95)
    return References(filtered[0], filtered[1], first, last, lit)


def object_ratio(blocks, refs: References, params: VolumeParams) -> float:
    """The median of I / reference over the pixels that are clearly object (below half the
    segmentation threshold) in ``blocks`` — ``(frames (t, V, U), t)`` pairs —, or 0 when
    there are none. A half-covered pixel is then (1 + ratio) / 2 of the reference, not 1/2:
    without this the 0.5 isosurface lies inside the object (by ~0.1 px on the virtual rig)."""
    samples = []
    for block, t in blocks:
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.asarray(block, np.float32) / refs.at(t)
        ratio = ratio[:, refs.lit]
        samples.append(ratio[np.isfinite(ratio) & (ratio < 0.5 * params.threshold_fraction)])
    values = np.concatenate(samples) if samples else np.zeros(0)
    if len(values) < max(1, params.min_region_px):
        return 0.0
    return float(np.clip(np.median(values), 0.0, 0.5 * params.threshold_fraction))


def _invert_small(mask: np.ndarray, min_px: int) -> np.ndarray:
    """``mask`` with its slice-wise 4-connected regions smaller than ``min_px`` removed."""
    labels, count = ndimage.label(mask, structure=_SLICE_FOUR)
    if count == 0:
        return mask
    sizes = np.bincount(labels.ravel())
    small = sizes < min_px
    small[0] = False
    return mask & ~small[labels]


def segment_block(block: np.ndarray, t: np.ndarray, refs: References,
                  params: VolumeParams) -> tuple[np.ndarray, dict]:
    """Steps 1 and 2 on frames ``t`` (absolute indices): the stored occupancy (uint8) and
    the block's box statistics (`box_statistics`)."""
    block = np.asarray(block, np.float32)
    ref = refs.at(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        darkening = 1.0 - block / ref
    raw = darkening > (1.0 - params.threshold_fraction)     # I < threshold · ref
    raw[:, ~refs.lit] = False
    grey = np.clip(darkening / (1.0 - refs.object_ratio), 0.0, 1.0)
    grey[:, ~refs.lit] = 0.0
    filtered = raw
    if params.min_region_px > 1:
        filtered = _invert_small(filtered, params.min_region_px)
        lit = _invert_small(~filtered & refs.lit[None], params.min_region_px)
        filtered = ~lit & refs.lit[None]
    occupancy = np.where(filtered == raw, grey, filtered.astype(np.float32))
    stored = np.rint(occupancy * FULL).astype(np.uint8)
    return stored, box_statistics(stored >= 128, refs.lit, params.shadow_gap_px,
                                  params.horizontal_min_height_px)


def box_statistics(obj: np.ndarray, lit: np.ndarray, gap_px: int = 0,
                   min_height_px: int = 0) -> dict:
    """Per block: object pixels touching each side's edge run and the object's extent.

    A dark run reaching the left or right image edge (through pixels outside the sheet too)
    is a candidate shadow; the object's box is the extent of the object pixels outside such
    runs, for each side the shadows may be on, without features under ``min_height_px``
    high (needle shadows that leave a tilted sheet before the image edge).
    """
    dark = obj | ~lit[None]
    if gap_px > 0:
        # noise breaks a shadow's edge rows into fragments: short lit gaps do not end a run
        pad = gap_px + 1
        padded = np.pad(dark, ((0, 0), (0, 0), (pad, pad)), constant_values=True)
        dark = ndimage.binary_closing(padded, structure=np.ones((1, 1, gap_px + 1), bool))[
            :, :, pad:-pad]
    width = obj.shape[2]
    lit_pixels = ~dark
    # right edge run starts after the last lit pixel of the row; left ends before the first
    any_lit = lit_pixels.any(axis=2)
    right_start = np.where(any_lit, width - np.argmax(lit_pixels[:, :, ::-1], axis=2), 0)
    left_stop = np.where(any_lit, np.argmax(lit_pixels, axis=2), width)
    u = np.arange(width)
    solid = obj if min_height_px <= 1 else ndimage.binary_opening(
        obj, structure=np.ones((1, min_height_px, 1), bool))
    stats = {}
    for side, outside in (("right", u[None, None] >= right_start[..., None]),
                          ("left", u[None, None] < left_stop[..., None])):
        run_object = obj & outside
        inner = solid & ~outside
        stats[side] = {"run_pixels": int(run_object.sum()),
                       "t": np.flatnonzero(inner.any(axis=(1, 2))),
                       "v": np.flatnonzero(inner.any(axis=(0, 2))),
                       "u": np.flatnonzero(inner.any(axis=(0, 1)))}
    stats["edge_columns"] = (int(obj[:, :, 0].sum()), int(obj[:, :, -1].sum()))
    stats["columns"] = obj.sum(axis=(0, 1))
    stats["solid_u"] = np.flatnonzero(solid.any(axis=(0, 1)))
    return stats


@dataclass(frozen=True)
class ObjectBox:
    """The object's box in space-time (inclusive, absolute frame indices) and the laser's
    side of the image (the shadows point away from it)."""

    t: tuple[int, int]
    v: tuple[int, int]
    u: tuple[int, int]
    laser_side: str          # "left" (u = 0) or "right"


def merge_box(stats: list[tuple[int, dict]], shape_vu: tuple[int, int],
              name: str = "the sweep") -> ObjectBox:
    """The object's box from the blocks' statistics ``(first frame, stats)``; raises
    `VolumeError` when no object is left or it touches the image's edge."""
    right_runs = sum(s["right"]["run_pixels"] for _, s in stats)
    left_runs = sum(s["left"]["run_pixels"] for _, s in stats)
    # shadows run away from the laser: to the image edge, or at least beyond the object
    columns = sum(s["columns"] for _, s in stats)
    solid = np.concatenate([s["solid_u"] for _, s in stats])
    beyond = (0, 0) if len(solid) == 0 else (int(columns[:solid.min()].sum()),
                                             int(columns[solid.max() + 1:].sum()))
    shadow_side = "left" if (left_runs, beyond[0]) > (right_runs, beyond[1]) else "right"
    laser_side = "right" if shadow_side == "left" else "left"
    t_all, v_all, u_all = [], [], []
    for first, s in stats:
        t_all.append(s[shadow_side]["t"] + first)
        v_all.append(s[shadow_side]["v"])
        u_all.append(s[shadow_side]["u"])
    t_all, v_all, u_all = (np.concatenate(a) for a in (t_all, v_all, u_all))
    if len(t_all) == 0:
        raise VolumeError(f"{name}: no object left after segmentation (empty volume)")
    height, width = shape_vu
    laser_edge = sum(s["edge_columns"][0 if laser_side == "left" else 1] for _, s in stats)
    if v_all.min() == 0 or v_all.max() == height - 1 or laser_edge > 0:
        raise VolumeError(f"{name}: the object reaches the edge of the image (larger than the "
                          "calibrated volume)")
    return ObjectBox((int(t_all.min()), int(t_all.max())), (int(v_all.min()), int(v_all.max())),
                     (int(u_all.min()), int(u_all.max())), laser_side)


def shadow_map(block: np.ndarray, box: ObjectBox, margin: int) -> np.ndarray:
    """``(t, v)`` bool: rows of the block with object-class pixels beyond the box on the side
    away from the laser (seed: features outside the object's bounding box)."""
    obj = np.asarray(block) >= 128
    if box.laser_side == "left":
        beyond = obj[:, :, box.u[1] + margin + 1:]
    else:
        beyond = obj[:, :, :max(0, box.u[0] - margin)]
    return beyond.any(axis=2)


def _towards_laser(array: np.ndarray, box: ObjectBox) -> np.ndarray:
    """A view in which u grows away from the laser."""
    return array if box.laser_side == "left" else array[..., ::-1]


def _far_column(box: ObjectBox, params: VolumeParams, width: int) -> int:
    """The box's far edge (plus the margin) in the towards-laser view."""
    far = box.u[1] + params.shadow_margin_px if box.laser_side == "left" \
        else width - 1 - (box.u[0] - params.shadow_margin_px)
    return int(np.clip(far, 0, width - 1))


def shadow_slope(obj: np.ndarray, cross_section: np.ndarray, far: int
                 ) -> tuple[float, float]:
    """(dv/du, centre u) of a shadow's streak beyond column ``far`` in a towards-laser view
    ``obj`` (t, v, u) bool: the least-squares line through its object pixels inside
    ``cross_section`` (t, v). A fan ray that is not an image row draws its shadow as a slanted
    line (straight: a line in the sheet's plane seen in perspective); (0, far) when the streak
    is too short to tell."""
    t, v, u = np.nonzero(obj[:, :, far + 1:] & cross_section[:, :, None])
    if len(u) < 3 or np.ptp(u) < 2:
        return 0.0, float(far)
    u = u + far + 1.0
    centre = float(u.mean())
    du = u - centre
    slope = float(np.sum(du * (v - v.mean())) / np.sum(du * du))
    return slope, centre


def _shifted(mask: np.ndarray, rows: int) -> np.ndarray:
    """``mask`` (t, v) moved by ``rows`` in v (positive: down), zero-filled."""
    if rows == 0:
        return mask
    out = np.zeros_like(mask)
    if abs(rows) < mask.shape[1]:
        if rows > 0:
            out[:, rows:] = mask[:, :-rows]
        else:
            out[:, :rows] = mask[:, -rows:]
    return out


def trace_shadow(block: np.ndarray, cross_section: np.ndarray, box: ObjectBox,
                 params: VolumeParams) -> np.ndarray:
    """Invalid voxels ``(t, v, u)`` bool of one shadow in ``block`` (a sub-stack covering it
    and the rows its streak crosses).

    The shadow's cross-section (dilated by ``shadow_dilate_px``) is followed from the box's
    far edge towards the laser along the streak's own slope in the image (`shadow_slope`,
    measured beyond the box: the rig's fan rays are not image rows, and across a 15 mm
    object the streak moves several rows), until it is entirely lit for
    ``shadow_lit_columns`` columns; everything from there to the image edge is invalid.
    Through a hole of the object (a torus) the trace goes on: the shadow darkens the liquid
    there too.
    """
    obj = _towards_laser(np.asarray(block) >= 128, box)
    width = obj.shape[2]
    far = _far_column(box, params, width)
    slope, centre = shadow_slope(obj, cross_section, far)
    section = cross_section
    if slope != 0.0:
        # the streak's own cross-section: its columns beyond the box moved onto one line
        # (the map's rows are the union along the slanted streak, several rows too wide)
        aligned = np.zeros_like(cross_section)
        for u in range(far + 1, width):
            aligned |= _shifted(obj[:, :, u] & cross_section,
                                -int(round(slope * (u - centre))))
        if aligned.any():
            section = aligned
    dilate = params.shadow_dilate_px
    grown = ndimage.binary_dilation(section, iterations=dilate) if dilate else section
    beyond = ndimage.binary_dilation(cross_section, iterations=dilate) if dilate \
        else cross_section
    masks = {}

    def mask(u: int) -> np.ndarray:
        rows = int(round(slope * (u - centre)))
        if rows not in masks:
            masks[rows] = _shifted(grown, rows)
        # beyond the box (set to liquid) the map's whole rows as well
        return masks[rows] | beyond if u > far else masks[rows]

    dark_columns = np.array([obj[:, :, u][mask(u)].any() for u in range(width)])
    stop, lit_run = 0, 0
    for u in range(far, -1, -1):
        lit_run = 0 if dark_columns[u] else lit_run + 1
        if lit_run >= params.shadow_lit_columns:
            stop = u + lit_run
            break
    invalid = np.zeros(obj.shape, bool)
    for u in range(stop, width):
        invalid[:, :, u] = mask(u)
    return _towards_laser(invalid, box)


def diffuse(values: np.ndarray, invalid: np.ndarray, iterations: int) -> np.ndarray:
    """``values`` (float) with the ``invalid`` voxels filled by 3D diffusion (Jacobi
    iterations of the 6-neighbour mean, valid voxels fixed; edges are mirrored)."""
    result = np.array(values, np.float32)
    if not invalid.any():
        return result
    known = ~invalid
    # start from the mean of the valid voxels in each invalid voxel's row neighbourhood
    result[invalid] = result[known].mean() if known.any() else 0.5
    for _ in range(iterations):
        padded = np.pad(result, 1, mode="edge")
        mean = (padded[:-2, 1:-1, 1:-1] + padded[2:, 1:-1, 1:-1] + padded[1:-1, :-2, 1:-1]
                + padded[1:-1, 2:, 1:-1] + padded[1:-1, 1:-1, :-2]
                + padded[1:-1, 1:-1, 2:]) / 6.0
        result[invalid] = mean[invalid]
    return result


def streak_wings(obj: np.ndarray, invalid: np.ndarray, outside: np.ndarray) -> np.ndarray:
    """Object-class voxels ``(t, v, u)`` bool that are a one-pixel fringe of the traced
    shadow ``invalid`` inside the box: next to it in the image (v), with liquid on their
    other side. The trace follows a straight streak of one cross-section; the rig's real
    streaks curve and fray by a pixel (lens distortion, noise on their half-lit edge rows),
    and such a fringe left as object in the liquid beside the object (a torus's sheet whose
    annulus ends before the box's edge) becomes a spur of the volume. Object inside the
    object has object on its other side and is kept. ``outside``: the columns beyond the
    box (already liquid)."""
    obj = obj & ~invalid & ~outside[None, None]
    pad_obj = np.pad(obj, ((0, 0), (1, 1), (0, 0)))
    pad_invalid = np.pad(invalid, ((0, 0), (1, 1), (0, 0)))
    above = pad_invalid[:, 2:] & ~pad_obj[:, :-2]        # the shadow below, liquid above
    below = pad_invalid[:, :-2] & ~pad_obj[:, 2:]
    return obj & (above | below)


def remove_shadows(read, write, shadows: np.ndarray, t_offset: int, box: ObjectBox,
                   params: VolumeParams, shape: tuple[int, int, int]) -> int:
    """Step 3 on a stored stack: trace every shadow of the ``(t, v)`` map ``shadows`` and
    fill it. ``read(t0, t1, v0, v1)`` / ``write(t0, v0, array)`` access the stored stack
    (frame indices relative to it); returns the number of shadows.

    Each shadow is traced in its frames over the whole image height (a slanted streak
    crosses other rows than its cross-section beyond the box), then filled in the rows it
    covers plus a halo. The shadow's one-pixel fringe in the liquid (`streak_wings`) is
    filled with it."""
    labels, count = ndimage.label(shadows, structure=np.ones((3, 3), bool))
    total_t, height, width = shape
    halo = params.shadow_dilate_px + 2
    for index, (ts, _) in enumerate(ndimage.find_objects(labels), start=1):
        t0, t1 = max(0, ts.start - halo), min(total_t, ts.stop + halo)
        sub = read(t0, t1, 0, height)
        section = labels[t0:t1] == index
        invalid = trace_shadow(sub, section, box, params)
        rows = np.flatnonzero(invalid.any(axis=(0, 2)))
        if len(rows) == 0:
            continue
        v0, v1 = max(0, int(rows[0]) - halo), min(height, int(rows[-1]) + 1 + halo)
        sub, invalid = sub[:, v0:v1], invalid[:, v0:v1]
        edge = box.u[1] + params.shadow_margin_px if box.laser_side == "left" \
            else box.u[0] - params.shadow_margin_px
        outside = np.zeros(width, bool)
        if box.laser_side == "left":
            outside[edge + 1:] = True
        else:
            outside[:max(0, edge)] = True
        values = sub.astype(np.float32) / FULL
        values[invalid & outside[None, None]] = 0.0       # beyond the object: liquid
        inside = invalid & ~outside[None, None]
        inside |= streak_wings(sub >= 128, inside, outside)
        values = diffuse(values, inside, params.diffusion_iterations)
        write(t0, v0, np.rint(values * FULL).astype(np.uint8))
    return count


def remove_thin_horizontal(block: np.ndarray, min_height: int) -> np.ndarray:
    """Step 4: object features less than ``min_height`` px high (in v) set to liquid."""
    block = np.asarray(block)
    if min_height <= 1:
        return block
    obj = block >= 128
    opened = ndimage.binary_opening(obj, structure=np.ones((1, min_height, 1), bool))
    return np.where(obj & ~opened, np.uint8(0), block)
