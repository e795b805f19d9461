"""Step 3 (needle shadows) on a constructed space-time stack whose truth is known pixel by
pixel: a torus-like sheet whose object ends before the box's edge, so a strip of liquid lies
inside the box, crossed by a shadow streak that frays by a pixel there."""
import numpy as np

from processing.volume.filters import FULL, ObjectBox, remove_shadows, shadow_map, streak_wings
from processing.volume.params import VolumeParams

T, V, U = 20, 60, 100
OBJECT_U = 45            # the object (u ≥ 45) in every sheet but the widest ones
BOX_U = 30               # the widest sheets reach u = 30: the box's edge away from the laser
STREAK_T, STREAK_V = (9, 11), (28, 31)


def _stack(fray: bool) -> np.ndarray:
    stack = np.zeros((T, V, U), np.uint8)
    stack[2:18, 10:51, OBJECT_U:86] = FULL
    stack[3:6, 10:51, BOX_U:86] = FULL            # the widest sheets set the box
    # the inclusion at u = 60 shadows everything towards u = 0 (the laser is on the right)
    stack[STREAK_T[0]:STREAK_T[1], STREAK_V[0]:STREAK_V[1], :60] = FULL
    if fray:
        # the streak's edge rows fray in the liquid strip: two more rows over a few columns
        # (one of them within the trace's dilation, the other beyond it)
        stack[STREAK_T[0]:STREAK_T[1], STREAK_V[1]:STREAK_V[1] + 2, 33:39] = FULL
    return stack


def _remove(stack: np.ndarray) -> int:
    params = VolumeParams()
    box = ObjectBox((2, 17), (10, 50), (BOX_U, 85), "right")
    shadows = shadow_map(stack, box, params.shadow_margin_px)

    def read(t0, t1, v0, v1):
        return stack[t0:t1, v0:v1].copy()

    def write(t0, v0, array):
        stack[t0:t0 + len(array), v0:v0 + array.shape[1]] = array

    return remove_shadows(read, write, shadows, 0, box, params, stack.shape)


def test_a_frayed_streak_leaves_no_object_in_the_liquid_strip():
    for fray in (False, True):
        stack = _stack(fray)
        truth = np.zeros_like(stack, bool)
        truth[2:18, 10:51, OBJECT_U:86] = True
        truth[3:6, 10:51, BOX_U:86] = True
        _remove(stack)
        found = stack >= 128
        # the liquid strip and the liquid beyond the box: no object left in them
        assert not (found & ~truth)[:, :, :OBJECT_U].any(), fray
        # the shadow inside the object is the object's again, the rest untouched
        assert found[STREAK_T[0]:STREAK_T[1], STREAK_V[0]:STREAK_V[1], OBJECT_U:60].all()
        assert np.array_equal(found[:, :20], truth[:, :20])


def test_the_fringe_is_the_streak_s_and_not_the_object_s():
    obj = np.zeros((3, 8, 6), bool)
    invalid = np.zeros_like(obj)
    invalid[1, 3:5, :] = True                 # the traced shadow: rows 3–4
    obj[1, 2, 0] = True                       # a fringe above it, liquid above that
    obj[1, 5, 1] = True                       # a fringe below it
    obj[1, 5:8, 2] = True                     # object continuing below: the object's
    obj[0, 2, 3] = True                       # another sheet: not next to the shadow
    obj[1, 2, 5] = True                       # a fringe beyond the box: already liquid
    outside = np.zeros(6, bool)
    outside[5] = True
    wings = streak_wings(obj, invalid, outside)
    assert sorted(map(tuple, np.argwhere(wings))) == [(1, 2, 0), (1, 5, 1)]
