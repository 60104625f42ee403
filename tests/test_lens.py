"""Lens distortion (vs_core.lens) as CameraInfo carries it: OpenCV's maps against the models' own
formulas, the distort -> undistort round trip over the image for every model and any calibrated
lens (Hypothesis), and what is refused."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from vs_core.lens import MODELS, Distortion, Lens

pytestmark = pytest.mark.unit

WIDTH = HEIGHT = 1024
K = np.array([[780.0, 0.0, 511.5], [0.0, 760.0, 509.0], [0.0, 0.0, 1.0]])
ROUND_TRIP_PX = 1e-6


def _image_points(step=32.0):
    """A grid over the image (edges included) [px]."""
    xs = np.r_[np.arange(-0.5, WIDTH - 0.5, step), WIDTH - 0.5]
    ys = np.r_[np.arange(-0.5, HEIGHT - 0.5, step), HEIGHT - 0.5]
    return np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)


def _normalised(xy):
    return np.stack([(xy[..., 0] - K[0, 2]) / K[0, 0], (xy[..., 1] - K[1, 2]) / K[1, 1]], -1)


def _pixels(n):
    return np.stack([n[..., 0] * K[0, 0] + K[0, 2], n[..., 1] * K[1, 1] + K[1, 2]], -1)


def _brown(n, k1, k2, p1, p2, k3, k4=0.0, k5=0.0, k6=0.0):
    """The radial-tangential model (rational when k4..k6 are given), written out."""
    x, y = n[..., 0], n[..., 1]
    r2 = x * x + y * y
    radial = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
    return np.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                     y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], -1)


def _equidistant(n, k1, k2, k3, k4):
    r = np.linalg.norm(n, axis=-1)
    theta = np.arctan(r)
    theta_d = theta * (1 + k1 * theta**2 + k2 * theta**4 + k3 * theta**6 + k4 * theta**8)
    scale = np.where(r > 0, theta_d / np.where(r > 0, r, 1.0), 1.0)
    return n * scale[..., None]


ORACLES = {"plumb_bob": _brown, "rational_polynomial": _brown, "equidistant": _equidistant}
EXAMPLES = {
    "plumb_bob": (-0.28, 0.09, 0.0008, -0.0012, -0.015),
    "rational_polynomial": (0.9, 0.35, 0.0006, -0.0004, 0.01, 1.2, 0.6, 0.05),
    "equidistant": (-0.02, 0.006, -0.004, 0.001),
}


@pytest.mark.parametrize("model", MODELS)
def test_distort_is_the_models_formula_in_ross_coefficient_order(model):
    """OpenCV's maps, driven with CameraInfo's D as given, against each model's formula: a wrong
    coefficient order or model would be pixels off."""
    D = EXAMPLES[model]
    xy = _image_points(64.0)
    expected = _pixels(ORACLES[model](_normalised(xy), *D))
    np.testing.assert_allclose(Distortion(model, D).distort(xy, K), expected, atol=1e-9)
    assert np.max(np.abs(expected - xy)) > 20.0  # a lens that matters


def _calibrated_radius(model, D):
    """How far out (normalised radius) the lens's radial map keeps increasing (slope > 0.3) from the
    centre, when that is at least where both the raw and the rectified image reach the image's
    corners (a calibrated lens over its image); else None. Beyond, a polynomial fit may fold back:
    a raw pixel then has no unique rectified point."""
    corners = _normalised(np.array([[-0.5, -0.5], [WIDTH - 0.5, -0.5], [-0.5, HEIGHT - 0.5], [WIDTH - 0.5, HEIGHT - 0.5]]))
    r_image = float(np.max(np.linalg.norm(corners, axis=-1)))
    r = np.linspace(0.0, 3.0, 3001)
    radial = D if model == "equidistant" else D[:2] + (0.0, 0.0) + D[4:]  # without the tangential terms
    radius = ORACLES[model](np.stack([r, np.zeros_like(r)], -1), *radial)[:, 0]
    steep = np.r_[np.diff(radius) > 0.3 * (r[1] - r[0]), False]
    end = int(np.argmin(steep))  # the first r where the map stops increasing
    reached = np.flatnonzero((r >= r_image) & (radius >= r_image))
    return float(r[end]) if reached.size and reached[0] < end else None


def _coefficients(model):
    k = st.floats(-0.5, 0.5)
    small = st.floats(-0.1, 0.1)
    tangential = st.floats(-0.005, 0.005)
    if model == "plumb_bob":
        return st.tuples(k, st.floats(-0.3, 0.3), tangential, tangential, small)
    if model == "rational_polynomial":
        return st.tuples(k, st.floats(-0.3, 0.3), tangential, tangential, small, k, st.floats(-0.3, 0.3), small)
    return st.tuples(st.floats(-0.1, 0.1), st.floats(-0.05, 0.05), st.floats(-0.02, 0.02), st.floats(-0.01, 0.01))


def _round_trip(model, D):
    r_calibrated = _calibrated_radius(model, D)
    assume(r_calibrated is not None)
    lens = Lens(K, Distortion(model, D))
    raw = _image_points(64.0)
    # Rectified points whose image through the lens falls on the sensor (from a grid reaching well
    # beyond it: barrel distortion brings points from outside the pinhole image in).
    wide = np.stack(np.meshgrid(np.linspace(-0.75 * WIDTH, 1.75 * WIDTH, 41),
                                np.linspace(-0.75 * HEIGHT, 1.75 * HEIGHT, 41)), -1).reshape(-1, 2)
    wide = wide[np.linalg.norm(_normalised(wide), axis=-1) < r_calibrated]
    imaged = lens.distort(wide)
    seen = np.all((imaged >= -0.5) & (imaged <= [WIDTH - 0.5, HEIGHT - 0.5]), axis=-1)
    assert np.count_nonzero(seen) > 50
    rectified_trip = lens.undistort(imaged[seen])  # a rectified point, imaged, undistorted again
    raw_trip = lens.distort(lens.undistort(raw))  # a raw pixel, undistorted, imaged again
    assert np.max(np.linalg.norm(rectified_trip - wide[seen], axis=-1)) < ROUND_TRIP_PX
    assert np.max(np.linalg.norm(raw_trip - raw, axis=-1)) < ROUND_TRIP_PX


@settings(max_examples=25)
@given(_coefficients("plumb_bob"))
def test_plumb_bob_round_trip_over_the_image(D):
    _round_trip("plumb_bob", D)


@settings(max_examples=25)
@given(_coefficients("rational_polynomial"))
def test_rational_polynomial_round_trip_over_the_image(D):
    _round_trip("rational_polynomial", D)


@settings(max_examples=25)
@given(_coefficients("equidistant"))
def test_equidistant_round_trip_over_the_image(D):
    _round_trip("equidistant", D)


def test_no_distortion_is_the_identity():
    xy = _image_points(128.0)
    for d in (Distortion(), Distortion("", ()), Distortion("plumb_bob", (0.0,) * 5), Distortion("equidistant", (0.0,) * 4)):
        assert d.is_identity
        np.testing.assert_array_equal(d.distort(xy, K), xy)
        np.testing.assert_array_equal(d.undistort(xy, K), xy)


@pytest.mark.parametrize("model,D,match", [
    ("fov", (0.9,), "distortion model 'fov' is not supported; supported: plumb_bob"),
    ("", (0.1, 0.0, 0.0, 0.0, 0.0), "distortion model '' is not supported"),
    ("plumb_bob", (0.1, 0.0, 0.0, 0.0), "plumb_bob takes 5 coefficients \\(D\\), got 4"),
    ("plumb_bob", (0.1,) * 8, "plumb_bob takes 5 coefficients \\(D\\), got 8"),
    ("rational_polynomial", (0.1,) * 5, "rational_polynomial takes 8 coefficients"),
    ("equidistant", (0.1,) * 5, "equidistant takes 4 coefficients"),
    ("plumb_bob", (0.1, math.nan, 0.0, 0.0, 0.0), "must be finite"),
])
def test_unknown_models_and_wrong_counts_are_refused_by_name(model, D, match):
    with pytest.raises(ValueError, match=match):
        Distortion(model, D)


def test_a_lens_that_folds_over_the_image_is_recognised():
    """k1 = -0.5 alone bends the image's corners back inwards: no inverse there."""
    folding = Distortion("plumb_bob", (-0.5, 0.0, 0.0, 0.0, 0.0))
    assert folding.round_trip_error_px(K, WIDTH, HEIGHT, step_px=32.0) > 1.0
    assert Distortion("plumb_bob", EXAMPLES["plumb_bob"]).round_trip_error_px(K, WIDTH, HEIGHT, step_px=32.0) < ROUND_TRIP_PX
