"""Images of the target and their detection, without ROS: the
renderer (vs_sim.render) against exact areas and projections, the detector (vs_perception.detect)
against the simulator's exact projections over many poses, with and without image noise, and the
cases that must give no features."""

import dataclasses
import functools

import numpy as np
import pytest

from vs_core import tasks
from vs_core.camera import project
from vs_core.geometry import make_pose, so3_exp
from vs_core.lens import Distortion
from vs_core.marker import Marker
from vs_core.scene import Scene, camera_points
from vs_perception.detect import (
    DetectionStatus, DetectorConfig, MarkerDetector, corner_depths, refine_edges,
)
from vs_sim.render import Appearance, MarkerRenderer, Sensor

pytestmark = pytest.mark.unit

SCENE = Scene()
RENDERER = MarkerRenderer()
DETECTOR = MarkerDetector()
NOISY = Appearance(noise_sigma=4.0, blur_sigma_px=0.8)
"""Image noise of the accuracy test: sigma 4 grey levels (2% of the print's contrast) and a blur of
0.8 px, about what a good machine-vision camera gives at this exposure."""
LENSES = {
    "plumb_bob": Distortion("plumb_bob", (-0.28, 0.09, 0.0008, -0.0012, -0.015)),
    "rational_polynomial": Distortion("rational_polynomial", (0.9, 0.35, 0.0006, -0.0004, 0.01, 1.2, 0.6, 0.05)),
    "equidistant": Distortion("equidistant", (-0.02, 0.006, -0.004, 0.001)),
}
"""Strong lenses of each model (a wide-angle lens's barrel distortion: the image's corners move by
90 to 120 px on the 1024 px sensor)."""


# --- the renderer ---------------------------------------------------------------------------------

def _cell_polygons(renderer, T_wc):
    """Image polygons (M, 4, 2) of the marker's black cells, projected exactly."""
    marker = renderer.marker
    cells = marker.cell_image() == 0
    H = renderer.homography(T_wc)
    q = marker.quiet_zone_cells
    polys = []
    for r, c in zip(*np.nonzero(cells)):
        s0, t0 = q + c - 0.5, q + r - 0.5
        corners = np.array([[s0, t0, 1], [s0 + 1, t0, 1], [s0 + 1, t0 + 1, 1], [s0, t0 + 1, 1]], float) @ H.T
        polys.append(corners[:, :2] / corners[:, 2:])
    return np.array(polys)


def _shoelace(p):
    x, y = p[..., 0], p[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, -1) - np.roll(x, -1, -1) * y, -1))


def _rolled(task, value, roll_deg):
    return tasks.start_pose(task, np.array(value)) @ make_pose(so3_exp(np.array([0.0, 0.0, np.radians(roll_deg)])), np.zeros(3))


@pytest.mark.parametrize("name,pose,rel", [
    ("t1 30", tasks.start_pose("t1", np.array(30.0)), 2e-3),
    ("t2 -0.5 rolled 7", _rolled("t2", -0.5, 7.0), 2e-3),
    ("t2 0.8 rolled 11", _rolled("t2", 0.8, 11.0), 2e-3),
    ("t3 20", tasks.start_pose("t3", np.array(20.0)), 2e-3),
    ("t4 50", tasks.start_pose("t4", np.array(50.0)), 2e-3),
    # Edges along the pixel grid: every edge pixel's coverage is quantised the same way, by up to
    # 1 / (2 * 16) of a pixel for 16 x 16 samples; the 30 black cells' outline is ~500 px long.
    ("t2 -0.5 square to the grid", tasks.start_pose("t2", np.array(-0.5)), 500 / 32 / 1264),
])
def test_rendered_black_area_is_the_exact_projected_area(name, pose, rel):
    """Antialiasing oracle: on a white background, the darkness summed over the image equals the
    exact area of the projected black cells (within the 8-bit rounding and the sampling)."""
    r = MarkerRenderer(appearance=Appearance(black=0.0, white=255.0, background=255.0, supersampling=16))
    image = r.render(pose).astype(float)
    darkness = np.sum(255.0 - image) / 255.0
    exact = np.sum(_shoelace(_cell_polygons(r, pose)))
    assert darkness == pytest.approx(exact, rel=rel), (name, darkness, exact)


def test_marker_corners_are_the_cores_projections_of_the_target_points():
    rng = np.random.default_rng(3)
    sensor = Sensor(800, 600, 700.0, 690.0, 390.25, 310.5)
    r = MarkerRenderer(sensor=sensor)
    for _ in range(20):
        T = make_pose(so3_exp(rng.normal(scale=0.3, size=3)), rng.normal(scale=0.1, size=3))
        xy, z = r.corners(T)
        X_c = camera_points(T, SCENE.target_points)
        np.testing.assert_allclose(z, X_c[:, 2])
        expected = np.stack([700.0 * X_c[:, 0] / X_c[:, 2] + 390.25, 690.0 * X_c[:, 1] / X_c[:, 2] + 310.5], -1)
        np.testing.assert_allclose(xy, expected, atol=1e-9)
    # With square pixels, to_core gives exactly vs_core's features.
    T = tasks.start_pose("t3", np.array(25.0))
    xy, _ = RENDERER.corners(T)
    np.testing.assert_allclose(RENDERER.sensor.to_core(xy), project(camera_points(T, SCENE.target_points)), atol=1e-9)
    np.testing.assert_allclose(RENDERER.sensor.from_core(RENDERER.sensor.to_core(xy)), xy, atol=1e-9)


def _ray_cast(renderer, T_wc, offset=(0.0, 0.0)):
    """Reference renderer: one ray per pixel (its centre + ``offset``), traced back through the lens
    exactly (``Sensor.undistort``) and intersected with the sheet's plane in front of the camera,
    nearest texel (what ``render`` computes with supersampling 1)."""
    s, a, m = renderer.sensor, renderer.appearance, renderer.marker
    x, y = np.meshgrid(np.arange(s.width, dtype=float) + offset[0], np.arange(s.height, dtype=float) + offset[1])
    if not s.distortion.is_identity:
        x, y = np.moveaxis(s.undistort(np.stack([x, y], -1)), -1, 0)
    d_c = np.stack([(x - s.cx) / s.fx, (y - s.cy) / s.fy, np.ones_like(x)], -1)
    R, c = T_wc[:3, :3], T_wc[:3, 3]
    d_w = d_c @ R.T
    P = renderer.scene.target_points
    n = np.cross(P[1] - P[0], P[3] - P[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.dot(P[0] - c, n) / (d_w @ n)
    hit = c + t[..., None] * d_w
    cells = m.cells
    e_s, e_t = (P[1] - P[0]) / cells, (P[3] - P[0]) / cells
    origin = P[0] - (m.quiet_zone_cells - 0.5) * (e_s + e_t)
    st = np.linalg.lstsq(np.stack([e_s, e_t], 1), (hit - origin).reshape(-1, 3).T, rcond=None)[0].T.reshape(x.shape + (2,))
    col, row = np.rint(st[..., 0]).astype(int), np.rint(st[..., 1]).astype(int)
    n_sheet = m.sheet_cells
    on = (t > 0) & (col >= 0) & (col < n_sheet) & (row >= 0) & (row < n_sheet)
    front = np.dot(c - origin, n) < 0
    sheet = m.sheet_image() > 0 if front else np.ones((n_sheet, n_sheet), bool)
    value = np.where(sheet[np.clip(row, 0, n_sheet - 1), np.clip(col, 0, n_sheet - 1)], a.white, a.black)
    return np.where(on, value, a.background).astype(np.uint8)


@pytest.mark.parametrize("name,pose", [
    ("goal", np.eye(4)),
    ("t4 40", tasks.start_pose("t4", np.array(40.0))),
    ("t1 120 near", make_pose(so3_exp(np.array([0.1, -0.2, np.radians(120)])), np.array([0.02, 0.01, 1.0]))),
    ("sheet across the camera plane", make_pose(so3_exp(np.array([0.0, np.radians(85.0), 0.0])), np.array([0.0, 0.0, 1.39]))),
    ("from behind", make_pose(so3_exp(np.array([0.0, np.pi, 0.0])), np.array([0.0, 0.0, 2.6]))),
])
def test_render_matches_a_ray_cast_reference(name, pose):
    """Point sampling (supersampling 1) equals casting a ray per pixel, including a sheet that
    reaches behind the camera (only the part in front is drawn; the homography alone would mirror
    the rest onto the image) and a sheet seen from behind (blank paper)."""
    sensor = Sensor(320, 240, 300.0, 300.0, 160.5, 118.0)
    r = MarkerRenderer(sensor=sensor, appearance=Appearance(supersampling=1))
    image, reference = r.render(pose), _ray_cast(r, pose)
    mismatch = np.count_nonzero(image != reference)
    assert mismatch <= 0.001 * image.size, (name, mismatch)
    assert np.count_nonzero(reference != round(r.appearance.background)) > 100, name  # the sheet is in view


SMALL_LENSES = {
    "plumb_bob": Distortion("plumb_bob", (-0.3, 0.1, 0.001, -0.002, 0.0)),
    "rational_polynomial": Distortion("rational_polynomial", (0.6, 0.2, 0.0, 0.001, 0.0, 0.9, 0.3, 0.0)),
    "equidistant": Distortion("equidistant", (0.05, -0.02, 0.004, -0.001)),
}


@pytest.mark.parametrize("model", SMALL_LENSES)
def test_render_through_a_lens_matches_a_ray_cast_reference(model):
    """A distorted sensor: each pixel is the texel its ray meets, the ray traced back through the lens
    (cv2.undistortPoints) exactly, as the reference does; where the sheet is, the marker's corners
    are where the lens images them."""
    sensor = Sensor(320, 240, 300.0, 300.0, 160.5, 118.0, SMALL_LENSES[model])
    r = MarkerRenderer(sensor=sensor, appearance=Appearance(supersampling=1))
    T = make_pose(so3_exp(np.array([0.15, -0.1, 0.4])), np.array([-0.2, -0.1, 0.7]))  # near the right edge
    image, reference = r.render(T), _ray_cast(r, T)
    assert np.count_nonzero(image != reference) <= 0.001 * image.size
    assert np.count_nonzero(reference != round(r.appearance.background)) > 1000
    raw, rectified = r.corners(T)[0], r.corners(T, rectified=True)[0]
    np.testing.assert_allclose(raw, sensor.distort(rectified))
    assert np.max(np.abs(raw - rectified)) > 10.0  # the lens moves them
    assert np.count_nonzero(image != MarkerRenderer(sensor=dataclasses.replace(sensor, distortion=Distortion()),
                                                    appearance=Appearance(supersampling=1)).render(T)) > 500


def test_supersamples_through_a_lens_are_the_exact_trace():
    """Supersampling 3 through a lens: the mean over the 9 samples of each pixel (their rectified
    positions from a Taylor expansion about the pixel centre) is the mean of 9 exactly traced rays."""
    sensor = Sensor(160, 120, 150.0, 150.0, 79.5, 59.5, SMALL_LENSES["plumb_bob"])
    appearance = Appearance(supersampling=3)
    r = MarkerRenderer(sensor=sensor, appearance=appearance)
    T = make_pose(so3_exp(np.array([0.1, 0.2, 0.7])), np.array([0.05, 0.08, 0.9]))
    from vs_sim.render import sample_offsets

    one = MarkerRenderer(sensor=sensor, appearance=Appearance(supersampling=1))
    exact = np.mean([_ray_cast(one, T, offset).astype(np.float32) for offset in sample_offsets(3)], axis=0)
    exact = np.clip(np.rint(exact), 0, 255).astype(np.uint8)
    image = r.render(T)
    assert np.count_nonzero(image != exact) <= 0.001 * image.size
    assert np.count_nonzero((image != image.min()) & (image != image.max()) & (image != round(appearance.background))) > 100


def test_a_lens_that_folds_over_the_sensor_is_refused():
    folding = Sensor(320, 240, 200.0, 200.0, 159.5, 119.5, Distortion("plumb_bob", (-0.5, 0.0, 0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="not invertible over the 320 x 240 px sensor"):
        MarkerRenderer(sensor=folding)


def test_nothing_outside_the_sensor_or_behind_the_camera_is_seen():
    background = np.full((1024, 1024), round(RENDERER.appearance.background), np.uint8)
    beside = make_pose(np.eye(3), np.array([2.0, 0.0, 0.0]))  # target 2 m to the left: off the sensor
    behind = make_pose(so3_exp(np.array([0.0, np.pi, 0.0])), np.zeros(3))  # facing away from it
    for T in (beside, behind):
        np.testing.assert_array_equal(RENDERER.render(T), background)


def test_the_back_of_the_sheet_is_blank_paper():
    T = make_pose(so3_exp(np.array([0.0, np.pi, 0.0])), np.array([0.0, 0.0, 2.8]))  # behind the target, facing it
    image = RENDERER.render(T)
    a = RENDERER.appearance
    assert image.min() >= round(a.background) and np.count_nonzero(image == round(a.white)) > 1000
    assert DETECTOR.detect(image).status == DetectionStatus.NO_MARKER


def test_pixel_noise_is_reproducible_per_seed_and_iteration():
    r = MarkerRenderer(appearance=Appearance(noise_sigma=5.0))
    T = tasks.start_pose("t1", np.array(40.0))
    a = r.render(T, seed=7, iteration=3)
    np.testing.assert_array_equal(a, r.render(T, seed=7, iteration=3))
    assert not np.array_equal(a, r.render(T, seed=7, iteration=4))
    assert not np.array_equal(a, r.render(T, seed=8, iteration=3))
    clean = RENDERER.render(T).astype(float)
    residual = a.astype(float) - clean
    assert np.mean(residual) == pytest.approx(0.0, abs=0.05)
    assert np.std(residual[:200, :200]) == pytest.approx(5.0, rel=0.03)


def test_blur_keeps_the_brightness_and_softens_the_edges():
    T = tasks.start_pose("t1", np.array(30.0))
    sharp = RENDERER.render(T).astype(float)
    blurred = MarkerRenderer(appearance=Appearance(blur_sigma_px=1.5)).render(T).astype(float)
    assert np.sum(blurred) == pytest.approx(np.sum(sharp), rel=1e-4)
    assert np.abs(np.diff(blurred, axis=1)).max() < 0.6 * np.abs(np.diff(sharp, axis=1)).max()


# --- detection accuracy ---------------------------------------------------------------------------

def accuracy_poses(n, seed=11):
    """n camera poses around the four tasks' starts: depth 0.5 to 2.4 m, any roll, tilt up to
    about 35 degrees, the target anywhere on the sensor away from its border."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        w = np.r_[rng.normal(scale=np.radians(20), size=2), rng.uniform(-np.pi, np.pi)]
        t = np.r_[rng.uniform(-0.25, 0.25, size=2), rng.uniform(-1.0, 0.9)]
        T = make_pose(so3_exp(w), t)
        xy, z = RENDERER.corners(T)
        if np.all(z > 0) and np.all(RENDERER.sensor.inside(xy, 12.0)):
            out.append(T)
    return out


POSES = accuracy_poses(150)


@functools.cache
def clean_image(k):
    """RENDERER's image of POSES[k], rendered once for the tests that read it (noise-free, so the same for any
    seed and iteration); read-only, so that no test changes what another reads."""
    image = RENDERER.render(POSES[k], seed=5, iteration=k)
    image.flags.writeable = False
    return image


@functools.cache
def clean_detection(k):
    """DETECTOR's detection in ``clean_image(k)``, computed once for the tests that read it."""
    det = DETECTOR.detect(clean_image(k))
    if det.corners is not None:
        det.corners.flags.writeable = False
    return det


def _corner_errors(renderer, detector, n_poses):
    """Corner errors [px] of ``detector`` on ``renderer``'s images of POSES[:n_poses] and the statuses; RENDERER's
    images (and DETECTOR's detections in them) are shared by the tests."""
    errors, statuses = [], []
    for k, T in enumerate(POSES[:n_poses]):
        if renderer is RENDERER:
            det = clean_detection(k) if detector is DETECTOR else detector.detect(clean_image(k))
        else:
            det = detector.detect(renderer.render(T, seed=5, iteration=k))
        statuses.append(det.status)
        if det.ok:
            errors.append(np.linalg.norm(det.corners - renderer.corners(T)[0], axis=-1))
    return np.concatenate(errors), statuses


@pytest.mark.parametrize("appearance,n_poses,median_max,worst_max", [
    (Appearance(), 150, 0.02, 0.1),
    (NOISY, 60, 0.06, 0.3),  # a noisy image renders 4x slower: fewer poses keep the unit tier fast
], ids=["clean", "noise4-blur0.8"])
def test_detected_corners_match_the_exact_projections_over_many_poses(appearance, n_poses, median_max, worst_max,
                                                                      record_property):
    renderer = RENDERER if appearance == RENDERER.appearance else MarkerRenderer(appearance=appearance)
    errors, statuses = _corner_errors(renderer, DETECTOR, n_poses)
    assert statuses == [DetectionStatus.OK] * n_poses
    median, worst = float(np.median(errors)), float(np.max(errors))
    record_property("median_corner_error_px", median)
    record_property("worst_corner_error_px", worst)
    print(f"\n{n_poses} poses, {appearance}: corner error median {median:.4f} px, "
          f"p95 {np.percentile(errors, 95):.4f} px, worst {worst:.4f} px")
    assert median < median_max and worst < worst_max


def _distorted_poses(renderer, n, seed):
    """n poses as ``accuracy_poses``, the marker's corners 12 px inside the distorted image."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        w = np.r_[rng.normal(scale=np.radians(20), size=2), rng.uniform(-np.pi, np.pi)]
        t = np.r_[rng.uniform(-0.25, 0.25, size=2), rng.uniform(-1.0, 0.9)]
        T = make_pose(so3_exp(w), t)
        xy, z = renderer.corners(T)
        if np.all(z > 0) and np.all(renderer.sensor.inside(xy, 12.0)):
            out.append(T)
    return out


def distorted_corner_errors(model, appearance, n, seed=13):
    """Detector corner errors [px] in the rectified image, on n rendered images through lens ``model``
    (every detection must succeed), and the same with the edge lines fitted in the raw image and
    only the corners undistorted."""
    sensor = dataclasses.replace(Sensor(), distortion=LENSES[model])
    renderer = MarkerRenderer(sensor=sensor, appearance=appearance)
    errors, straight = [], []
    for k, T in enumerate(_distorted_poses(renderer, n, seed)):
        image = renderer.render(T, seed=5, iteration=k)
        truth = renderer.corners(T, rectified=True)[0]
        det = DETECTOR.detect(image, sensor.lens)
        assert det.ok, (model, k, det.message)
        np.testing.assert_allclose(det.image_corners, sensor.distort(det.corners))
        errors.append(np.linalg.norm(det.corners - truth, axis=-1))
        straight.append(np.linalg.norm(sensor.undistort(DETECTOR.detect(image).corners) - truth, axis=-1))
    return np.concatenate(errors), np.concatenate(straight)


def test_detected_corners_through_a_lens_are_the_rectified_projections():
    """Through a strong lens, the detector's corners are the pinhole projections of K (the laws'
    model) within the accuracy test's bounds; fitting the edges as straight lines in the raw image,
    where they are bent, and undistorting only the corners is off by far more. (The accuracy test
    over many poses and every lens model is in the node tier: tests/test_perception_nodes.py.)"""
    errors, straight = distorted_corner_errors("plumb_bob", Appearance(), 5)
    assert np.median(errors) < 0.02 and np.max(errors) < 0.1, (np.median(errors), np.max(errors))
    assert np.max(straight) > 3 * np.max(errors)


def test_edge_fit_removes_the_bias_of_cornersubpix_alone(record_property):
    """cornerSubPix alone pulls the outer corners into the marker by tenths of a pixel; the edge fit
    does not (the reason it is the default)."""
    subpix = MarkerDetector(config=DetectorConfig(refinement="subpix"))
    e_subpix, _ = _corner_errors(RENDERER, subpix, 60)
    e_edges, _ = _corner_errors(RENDERER, DETECTOR, 60)
    record_property("subpix_median_px", float(np.median(e_subpix)))
    print(f"\ncornerSubPix only: median {np.median(e_subpix):.3f} px, worst {e_subpix.max():.3f} px; "
          f"with the edge fit: median {np.median(e_edges):.4f} px, worst {e_edges.max():.4f} px")
    assert np.median(e_edges) < np.median(e_subpix) / 10
    assert np.median(e_subpix) > 0.05  # the bias is real, or the comparison means nothing


def test_corner_order_follows_the_marker_through_any_roll():
    """t1 from 30 to 210 degrees: the corners come back in the target's order, not the image's."""
    for value in np.arange(30.0, 211.0, 20.0):
        T = tasks.start_pose("t1", np.array(value))
        det = DETECTOR.detect(RENDERER.render(T))
        assert det.ok, value
        np.testing.assert_allclose(det.corners, RENDERER.corners(T)[0], atol=0.05)


def test_features_are_relative_to_the_principal_point():
    sensor = Sensor(1024, 768, 780.0, 760.0, 530.0, 370.0)
    r = MarkerRenderer(sensor=sensor)
    T = tasks.start_pose("t4", np.array(30.0))
    det = DETECTOR.detect(r.render(T))
    assert det.ok
    f = sensor.to_core(det.corners)
    # The core's features at focal length fx (a convention error would be whole pixels off).
    np.testing.assert_allclose(f, project(camera_points(T, SCENE.target_points), 780.0), atol=0.1)


def test_corner_depths_from_the_marker_pose():
    worst = 0.0
    for k, T in enumerate(POSES[:80]):
        det = clean_detection(k)
        z = corner_depths(det.corners, RENDERER.sensor.K, SCENE.target_size_m)
        z_true = camera_points(T, SCENE.target_points)[:, 2]
        worst = max(worst, float(np.max(np.abs(z / z_true - 1.0))))
    assert worst < 0.01, worst
    # Face-on, where OpenCV's SOLVEPNP_IPPE_SQUARE returns NaN, the closed form is exact.
    det = DETECTOR.detect(RENDERER.render(np.eye(4)))
    np.testing.assert_allclose(corner_depths(det.corners, RENDERER.sensor.K, 0.1), 1.4, rtol=1e-3)
    collinear = np.array([[100.0, 100.0], [200.0, 100.0], [300.0, 100.0], [400.0, 100.0]])
    assert corner_depths(collinear, RENDERER.sensor.K, 0.1) is None


def test_edge_fit_falls_back_when_it_would_move_a_corner_far():
    image = RENDERER.render(np.eye(4))
    start = DETECTOR.detect(image).corners
    np.testing.assert_array_equal(refine_edges(image, start, 8, max_shift_px=1e-6), start)
    blank = np.full_like(image, 110)
    np.testing.assert_array_equal(refine_edges(blank, start, 8), start)


def test_episode_index_from_stamps():
    from vs_graph.episode_index import EpisodeIndex

    index = EpisodeIndex()
    assert [index.index(s) for s in (5, 3, 99)] == [(0, 0), (0, 1), (0, 2)]  # no episode: arrival order
    period = 31_250_000  # 32 Hz
    index.start(4, 1_000_000_000, 32.0, lockstep=True, seed=7)
    stamps = [1_000_000_000 + k * period for k in (0, 1, 1, 3, 2)]  # resent, dropped, reordered
    assert [index.index(s) for s in stamps] == [(4, 0), (4, 1), (4, 1), (4, 3), (4, 2)]
    assert index.index(999_999_999) is None and index.seed == 7
    index.start(5, 2_000_000_000, 30.0, lockstep=False)  # wall-clock stamps: arrival order
    assert [index.index(s) for s in (2_000_000_000, 2_040_000_000, 2_070_000_000)] == [(5, 0), (5, 1), (5, 2)]


# --- images that must give no features ------------------------------------------------------------

def test_no_marker_gives_no_corners():
    rng = np.random.default_rng(0)
    for image in (np.full((480, 640), 128, np.uint8), rng.integers(0, 256, (480, 640)).astype(np.uint8),
                  RENDERER.render(make_pose(np.eye(3), np.array([3.0, 0.0, 0.0])))):
        det = DETECTOR.detect(image)
        assert det.status == DetectionStatus.NO_MARKER and det.corners is None and det.ids == ()


def test_a_wrong_marker_is_reported_with_its_id():
    other = MarkerRenderer(marker=Marker(marker_id=17))
    det = DETECTOR.detect(other.render(tasks.start_pose("t1", np.array(30.0))))
    assert det.status == DetectionStatus.WRONG_ID and det.corners is None and det.ids == (17,)
    assert "saw id(s) 17" in det.message
    # Another dictionary's marker is no marker of ours at all.
    foreign = MarkerRenderer(marker=Marker("DICT_4X4_50", 0))
    assert not DETECTOR.detect(foreign.render(np.eye(4))).ok


def _pose_with_target_centre_at(x, y, roll_deg=0.0, depth=1.4):
    """Camera pose whose image shows the target's centre at pixel (x, y), rolled by roll_deg."""
    R = so3_exp(np.array([0.0, 0.0, np.radians(roll_deg)]))
    s = RENDERER.sensor
    centre_c = np.array([(x - s.cx) * depth / s.fx, (y - s.cy) * depth / s.fy, depth])
    return make_pose(R, np.array([0.0, 0.0, SCENE.goal_depth_m]) - R @ centre_c)


def test_a_marker_cut_by_the_border_never_gives_corners():
    """The target's centre on or near any image edge, any roll: never features; reported as
    partial_view when OpenCV still sees the cut quadrilateral, as no_marker otherwise."""
    side = 55.7
    statuses = []
    for roll in (0.0, 10.0, 30.0, 45.0, 120.0):
        for offset in np.linspace(-0.45, 0.45, 7) * side:
            for x, y in ((offset - 0.5, 400.0), (600.0, offset - 0.5), (1023.5 - offset, 300.0), (300.0, 1023.5 - offset)):
                T = _pose_with_target_centre_at(x, y, roll)
                assert not np.all(RENDERER.sensor.inside(RENDERER.corners(T)[0]))
                det = DETECTOR.detect(RENDERER.render(T))
                assert det.corners is None
                statuses.append(det.status)
    assert set(statuses) <= {DetectionStatus.PARTIAL_VIEW, DetectionStatus.NO_MARKER}
    assert DetectionStatus.PARTIAL_VIEW in statuses
    # A few pixels of the marker off the left edge: OpenCV still finds the cut quadrilateral.
    for roll in (0.0, 10.0):
        det = DETECTOR.detect(RENDERER.render(_pose_with_target_centre_at(side / 2 - 3.0, 400.0, roll)))
        assert det.status == DetectionStatus.PARTIAL_VIEW, (roll, det)


def test_a_marker_touching_the_border_is_a_partial_view():
    """Fully decodable, but a corner within border_margin_px of the edge: no corners."""
    side = 55.7
    T = _pose_with_target_centre_at(side / 2 + 1.0, 500.0)  # left corners 1.5 px inside the image
    det = DETECTOR.detect(RENDERER.render(T))
    assert det.status == DetectionStatus.PARTIAL_VIEW and det.corners is None and det.ids == (0,)
    loose = MarkerDetector(config=DetectorConfig(border_margin_px=0.0)).detect(RENDERER.render(T))
    assert loose.status in (DetectionStatus.OK, DetectionStatus.PARTIAL_VIEW, DetectionStatus.NO_MARKER)


def test_the_target_seen_twice_is_ambiguous():
    a = RENDERER.render(_pose_with_target_centre_at(300.0, 500.0))
    b = RENDERER.render(_pose_with_target_centre_at(700.0, 500.0))
    det = DETECTOR.detect(np.where(np.arange(1024) < 512, a, b))  # left half of one, right half of the other
    assert det.status == DetectionStatus.AMBIGUOUS and det.corners is None and det.ids == (0, 0)


def test_detector_refuses_what_is_not_a_grey_image():
    with pytest.raises(ValueError, match=r"image must be mono8"):
        DETECTOR.detect(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ValueError, match="marker_id must be an integer in \\[0, 586\\]"):
        Marker(marker_id=587)
    with pytest.raises(ValueError, match="unknown marker dictionary"):
        Marker("DICT_9X9")
    with pytest.raises(ValueError, match="refinement must be one of"):
        DetectorConfig(refinement="magic")

