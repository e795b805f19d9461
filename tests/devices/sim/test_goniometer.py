"""The virtual goniometer: camera on the turntable arm, filters, sources, sample sphere."""
from __future__ import annotations

import math

import numpy as np
import pytest

from devices.errors import DeviceNotConnected
from devices.manager import DeviceManager
from devices.profile import load_profile
from devices.sim.filter import SimFilter
from devices.sim.goniometer import SimGonioCamera
from devices.sim.light_selector import SimLightSelector
from devices.sim.turntable import SimTurntable
from processing.brrdf import optics
from processing.brrdf.geometry import half_difference, sphere_angles
from processing.brrdf.simulation import (ANCHOR_ELECTRONS, ANCHOR_EXPOSURE_S,
                                         RADIANCE_SCALE_E_PER_S)
from processing.rig.description import load_rig
from resources import resource_path

URL = "sim://goniometer"
# Odd sizes put a pixel centre on the sphere's centre: head-on to camera and light at β = 0.
WIDTH, HEIGHT = 81, 61


class Goniometer:
    """The five simulated devices of one goniometer scene, connected."""

    def __init__(self, **camera_settings):
        self.camera = SimGonioCamera(URL, **{"width": WIDTH, "height": HEIGHT,
                                             **camera_settings})
        self.turntable = SimTurntable(URL, speed_deg_per_s=3600.0)
        self.light_filter = SimFilter(f"{URL}/light-filter", settle_s=0.0)
        self.camera_filter = SimFilter(f"{URL}/camera-filter", settle_s=0.0)
        self.selector = SimLightSelector(URL, sources=list(optics.SOURCES))
        self.devices = (self.camera, self.turntable, self.light_filter, self.camera_filter,
                        self.selector)
        for device in self.devices:
            device.connect()

    def set(self, *, beta_deg: float | None = None, emission_nm: float | None = None,
            excitation_nm: float | None = None, source: str | None = "unchanged",
            exposure_s: float | None = None) -> None:
        if beta_deg is not None:
            self.turntable.move_to(math.radians(beta_deg)).wait(10.0)
        if emission_nm is not None:
            self.camera_filter.set_wavelength(emission_nm).wait(1.0)
        if excitation_nm is not None:
            self.light_filter.set_wavelength(excitation_nm).wait(1.0)
        if source != "unchanged":
            self.selector.select(source)
        if exposure_s is not None:
            self.camera.set_exposure(exposure_s)

    def close(self) -> None:
        for device in reversed(self.devices):
            device.close()


@pytest.fixture
def gonio():
    rig = Goniometer(material="spectralon")
    yield rig
    rig.close()


def electrons(image: np.ndarray, camera: SimGonioCamera) -> np.ndarray:
    sensor = camera.setup.sensor
    return (image.astype(np.float64) - sensor.black_dn) / sensor.gain_dn_per_e


def geometry(camera: SimGonioCamera, beta_rad: float):
    setup = camera.setup
    return sphere_angles(beta_rad, (setup.width, setup.height),
                         sphere_radius_mm=setup.sphere_radius_mm,
                         camera_distance_mm=setup.camera_distance_mm,
                         light_distance_mm=setup.light_distance_mm, margin=setup.margin)


# -- frames follow the scene ---------------------------------------------------------------------
def test_frame_metadata_names_the_capture(gonio):
    gonio.set(beta_deg=30.0, emission_nm=560.0, excitation_nm=540.0, source="xenon",
              exposure_s=0.25)
    frame = gonio.camera.snap()
    assert frame.image.shape == (HEIGHT, WIDTH) and frame.image.dtype == np.uint16
    extra = frame.meta.extra
    assert extra["beta_rad"] == pytest.approx(math.radians(30.0))
    assert (extra["emission_nm"], extra["excitation_nm"], extra["source"]) == (560.0, 540.0,
                                                                               "xenon")
    assert extra["material"] == "spectralon" and frame.meta.exposure_s == 0.25
    assert (extra["black_level_dn"], extra["saturation_dn"]) == (64, 4095)


def test_white_pixel_collects_what_the_chain_integral_predicts(gonio):
    """Spectralon head-on at β = 0, both filters at 650 nm, xenon: the anchor of K."""
    gonio.set(beta_deg=0.0, emission_nm=650.0, excitation_nm=650.0, source="xenon",
              exposure_s=ANCHOR_EXPOSURE_S)
    frames = np.stack([electrons(gonio.camera.snap().image, gonio.camera) for _ in range(24)])
    angles = geometry(gonio.camera, 0.0)
    chain = sum(w_c * w_l for w_c, w_l in zip(*optics.capture_weights(650.0, 650.0, "xenon")))
    dark = gonio.camera.setup.dark_current_e_per_s
    expected = ANCHOR_EXPOSURE_S * (RADIANCE_SCALE_E_PER_S * 0.99 * chain
                                    * np.cos(angles.theta_i) + dark)
    centre = (slice(HEIGHT // 2 - 3, HEIGHT // 2 + 4), slice(WIDTH // 2 - 3, WIDTH // 2 + 4))
    assert angles.theta_i[HEIGHT // 2, WIDTH // 2] == pytest.approx(0.0, abs=1e-9)
    measured = frames[:, centre[0], centre[1]].mean()
    assert measured == pytest.approx(expected[centre].mean(), rel=3e-3)
    assert expected[HEIGHT // 2, WIDTH // 2] == pytest.approx(
        0.99 * ANCHOR_ELECTRONS + ANCHOR_EXPOSURE_S * 0.2, rel=1e-9)
    # the shot noise is Poisson: variance = mean (plus read noise and quantisation)
    spread = frames[:, HEIGHT // 2, WIDTH // 2].std(ddof=1)
    assert spread == pytest.approx(math.sqrt(0.99 * ANCHOR_ELECTRONS), rel=0.35)


def test_the_blue_needs_longer_exposures_and_the_red_saturates(gonio):
    gonio.set(beta_deg=0.0, emission_nm=650.0, excitation_nm=650.0, source="xenon",
              exposure_s=2.0)
    assert gonio.camera.snap().image[HEIGHT // 2, WIDTH // 2] == 4095   # saturated
    red = optics.white_response(650.0, 650.0, "xenon")
    for wavelength, slower in ((500.0, 2.0), (440.0, 10.0)):
        gonio.set(emission_nm=wavelength, excitation_nm=wavelength, exposure_s=1.0)
        centre = electrons(gonio.camera.snap().image, gonio.camera)[HEIGHT // 2, WIDTH // 2]
        assert centre < ANCHOR_ELECTRONS / ANCHOR_EXPOSURE_S / slower
        assert optics.white_response(wavelength, wavelength, "xenon") < red / slower


def test_dark_frame_with_all_lights_off(gonio):
    gonio.set(emission_nm=600.0, excitation_nm=600.0, source=None, exposure_s=1.0)
    image = gonio.camera.snap().image
    assert abs(image.mean() - 64.0) < 0.5 and image.max() < 64 + 10


def test_background_around_the_sphere_is_black(gonio):
    gonio.set(emission_nm=600.0, excitation_nm=600.0, source="xenon", exposure_s=0.3)
    image = gonio.camera.snap().image
    angles = geometry(gonio.camera, 0.0)
    assert np.all(image[~angles.mask] < 64 + 10)
    assert np.median(image[angles.mask]) > 1000


def test_leds_light_the_sphere_past_the_light_filter(gonio):
    gonio.set(emission_nm=400.0, excitation_nm=600.0, source="uv-led-400", exposure_s=1.0)
    gonio.camera.set_frame_seed(7)
    first = gonio.camera.snap().image
    gonio.set(excitation_nm=450.0)
    gonio.camera.set_frame_seed(7)
    assert np.array_equal(gonio.camera.snap().image, first)
    assert electrons(first, gonio.camera)[HEIGHT // 2, WIDTH // 2] > 1000


# -- determinism ---------------------------------------------------------------------------------
def test_same_seed_and_frame_seed_give_the_same_frame_a_resumed_camera_too():
    rig = Goniometer(material="glossy-red", seed=5)
    try:
        rig.set(beta_deg=40.0, emission_nm=620.0, excitation_nm=620.0, source="xenon",
                exposure_s=0.2)
        run = [rig.camera.snap().image for _ in range(4)]
        assert not np.array_equal(run[0], run[1])              # fresh noise every frame
        rig.camera.close()
        rig.camera.connect()                                    # a resumed session
        rig.camera.set_frame_seed(2)
        assert np.array_equal(rig.camera.snap().image, run[2])
        assert np.array_equal(rig.camera.snap().image, run[3])
    finally:
        rig.close()
    other = Goniometer(material="glossy-red", seed=6)
    try:
        other.set(beta_deg=40.0, emission_nm=620.0, excitation_nm=620.0, source="xenon",
                  exposure_s=0.2)
        assert not np.array_equal(other.camera.snap().image, run[0])
    finally:
        other.close()


# -- the sample ------------------------------------------------------------------------------
def test_specular_highlight_sits_where_the_geometry_puts_the_half_vector_on_the_normal():
    rig = Goniometer(material="glossy-red", width=161, height=121)
    try:
        for beta_deg in (20.0, 60.0, 110.0):
            rig.set(beta_deg=beta_deg, emission_nm=460.0, excitation_nm=460.0, source="xenon",
                    exposure_s=0.2)      # red paint is dark at 460 nm: the highlight stands out
            image = rig.camera.snap().image.astype(float)
            angles = geometry(rig.camera, math.radians(beta_deg))
            theta_h = np.where(angles.mask, half_difference(angles.theta_o, angles.theta_i,
                                                            angles.phi_d)[0], np.inf)
            brightest = np.unravel_index(np.argmax(np.where(angles.mask, image, 0)),
                                         image.shape)
            expected = np.unravel_index(np.argmin(theta_h), image.shape)
            assert np.hypot(*np.subtract(brightest, expected)) <= 1.5, beta_deg
            assert theta_h[brightest] < math.radians(2.0)
    finally:
        rig.close()


def test_fluorescence_shows_off_diagonal_spectralon_only_crosstalk():
    rig = Goniometer(material="TEXTYELL", specular=0.0)
    try:
        rig.set(beta_deg=20.0, emission_nm=540.0, excitation_nm=460.0, source="xenon",
                exposure_s=8.0)
        yellow = electrons(rig.camera.snap().image, rig.camera)
        rig.camera.mount_material("spectralon")
        white = electrons(rig.camera.snap().image, rig.camera)
    finally:
        rig.close()
    centre = (HEIGHT // 2, WIDTH // 2)
    assert yellow[centre] > 1000                         # excited at 460, emits at 540 nm
    assert white[centre] < 0.05 * yellow[centre]         # only filter leakage


def test_mount_material_and_its_settings():
    rig = Goniometer(material="spectralon")
    try:
        assert rig.camera.material.name == "spectralon"
        mounted = rig.camera.mount_material("HERPIORA", roughness=0.1)
        assert mounted.name == "HERPIORA" and mounted.angular.roughness == 0.1
        assert rig.camera.material_settings() == {"material": "HERPIORA", "roughness": 0.1}
        with pytest.raises(ValueError, match="no material 'nosuch'"):
            rig.camera.mount_material("nosuch")
        with pytest.raises(ValueError, match="unknown material parameter"):
            rig.camera.mount_material("HERPIORA", shine=1.0)
        assert rig.camera.material.name == "HERPIORA"     # a failed mount changes nothing
    finally:
        rig.close()


def test_unknown_material_fails_the_connection_naming_it():
    camera = SimGonioCamera(URL, material="NOSUCH")
    with pytest.raises(DeviceNotConnected, match="NOSUCH.*sim://goniometer"):
        camera.connect()
    assert not camera.connected


@pytest.mark.parametrize("settings, message", [
    ({"bit_depth": 10}, "bit_depth"), ({"width": 4}, "8 × 8"), ({"exposure_s": 61}, "exposure_s"),
    ({"camera_distance_mm": 10.0}, "camera_distance_mm"), ({"glossy": 1}, "unknown setting"),
    ({"light_filter": "rig/light"}, "light_filter"), ({"roughness": "shiny"}, "roughness")])
def test_bad_settings_are_rejected_naming_them(settings, message):
    with pytest.raises(ValueError, match=message):
        SimGonioCamera(URL, **settings)


def test_sensor_defaults_are_the_firs_cameras():
    rig = load_rig(None)["camera"]
    camera = SimGonioCamera(URL)
    assert camera.setup.sensor.full_well_e == rig["full_well_e"]
    assert camera.setup.sensor.read_noise_e == rig["read_noise_e"]
    assert camera.setup.sensor.bit_depth == 12


def test_the_shipped_profile_connects_every_role_of_the_goniometer():
    profile = load_profile(resource_path("profiles", "goniometer.toml"))
    manager = DeviceManager(profile)
    try:
        slots = manager.connect_all()
        connected = {role for role, slot in slots.items() if slot.state == "connected"}
        assert connected == {"camera", "turntable", "light_filter", "camera_filter",
                             "light_selector"}, {r: s.error for r, s in slots.items()}
        assert set(manager.device("light_selector").sources) == set(optics.SOURCES)
        manager.device("light_selector").select("xenon")
        manager.device("camera_filter").set_wavelength(600.0).wait(1.0)
        manager.device("light_filter").set_wavelength(600.0).wait(1.0)
        frame = manager.device("camera").snap()
        assert frame.meta.extra["material"] == "TEXTYELL"
        assert frame.meta.extra["emission_nm"] == 600.0 and frame.image.shape == (240, 320)
    finally:
        manager.close_all()


# -- the spectral calibration on the virtual goniometer ---------------------------------------
LADDER_S = [0.001 * 4 ** k for k in range(8)]          # 1 ms … 16 s, every other doubling


def bispectral_capture(rig: Goniometer, beta_deg: float):
    """Every pair of the default grid, HDR-merged: (pixels, K) rates / cos θ_i of the pixels
    facing camera and light (cos > 0.8), and those pixels' angles."""
    from processing.brrdf.calibration import merge_exposures
    from processing.brrdf.grid import default_grid
    rig.set(beta_deg=beta_deg)
    angles = geometry(rig.camera, math.radians(beta_deg))
    use = angles.mask & (np.cos(angles.theta_i) > 0.8) & (np.cos(angles.theta_o) > 0.8)
    rates = []
    for emission, excitation in default_grid().pairs:
        source = optics.default_source(excitation)
        rig.set(emission_nm=emission, source=source,
                excitation_nm=excitation if source in optics.FILTERED_SOURCES else None)
        frames = []
        for exposure in LADDER_S:
            rig.camera.set_exposure(exposure)
            frames.append(rig.camera.snap().image)
        merged = merge_exposures(np.array(frames), LADDER_S, rig.camera.setup.sensor,
                                 dark_current_e_per_s=rig.camera.setup.dark_current_e_per_s)
        rates.append(merged.rate[use] / np.cos(angles.theta_i[use]))
    return np.array(rates).T, (angles.theta_o[use], angles.theta_i[use], angles.phi_d[use])


@pytest.fixture(scope="module")
def spectralon_calibration():
    from devices.sim.scene import reset_scenes
    from processing.brrdf.calibration import calibrate_spectralon, goniometer_chain
    from processing.brrdf.grid import default_grid
    reset_scenes()
    rig = Goniometer(material="spectralon", seed=1)
    try:
        captured, _ = bispectral_capture(rig, 0.0)
    finally:
        rig.close()
        reset_scenes()
    grid = default_grid()
    return calibrate_spectralon(captured.mean(axis=0), grid, goniometer_chain(grid))


def test_another_spectralon_capture_calibrates_to_rows_of_099(spectralon_calibration):
    """Calibrated on one capture (β = 0), a second one (β = 10°, other noise) sums to 0.99."""
    from processing.brrdf.calibration import row_sums
    rig = Goniometer(material="spectralon", seed=2)
    try:
        captured, _ = bispectral_capture(rig, 10.0)
    finally:
        rig.close()
    grid = spectralon_calibration.grid
    for crosstalk in (False, True):
        sums = row_sums(spectralon_calibration.apply(captured.mean(axis=0), crosstalk=crosstalk),
                        grid)
        assert np.allclose(sums, 0.99, rtol=0.005), sums
    corrected = spectralon_calibration.apply(captured.mean(axis=0))
    assert np.allclose(corrected[grid.diagonal], 0.99, rtol=0.005)
    assert np.all(np.abs(corrected[~grid.diagonal]) < 0.005)


@pytest.mark.parametrize("name, bound", [("TEXTYELL", 0.025), ("HERPIORA", 0.03),
                                         ("POLGREE", 0.035), ("CIBA12", 0.02)])
def test_calibrated_captures_of_the_measured_materials_match_the_ground_truth(
        spectralon_calibration, name, bound):
    """Simulator + Spectralon calibration against the true f̃ (diffuse samples, β = 40°):
    what is left is the filters' band averaging and the calibration's row normalisation
    (noise-free: 0.8–2.2 %)."""
    rig = Goniometer(material=name, specular=0.0, seed=3)
    try:
        captured, angles = bispectral_capture(rig, 40.0)
        truth = rig.camera.material.evaluate(*angles, spectralon_calibration.grid)
    finally:
        rig.close()
    estimate = spectralon_calibration.apply(captured)
    error = np.linalg.norm(estimate - truth) / np.linalg.norm(truth)
    assert error < bound, error
