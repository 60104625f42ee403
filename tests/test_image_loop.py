"""The whole image loop: sim -> camera_pose -> camera_node -> image -> detector_node -> features ->
controller -> cmd_twist -> sim, in one process (vs_orchestrator.image_loop), against the
feature-level loop on the same task.

The feature-level reference is the batch engine: the same node graph fed with the simulator's own
features reproduces it exactly (first test), so its episodes stand for the feature loop. The
controllers run unsaturated (max speeds .inf) so that both loops apply the same law.

Tolerances, and why:

- IBVS is well conditioned on this target: a feature error of d px moves its path by about
  d * z / lambda (0.02 px -> 36 um at 1.4 m) and shifts the success crossing (1 px) by at most an
  iteration or two. So: same halt, |delta iterations| <= 2, max camera excursion within 1 mm, max
  feature excursion within 0.5 px, max rotation within 0.2 deg, and the camera within 2 mm and 0.2 deg
  of the feature loop's at every common iteration.
- PC&SH's (Tx, Ty, wx, wy) partition is ill conditioned on a target this small (Tx and wy move its
  image almost alike): the feature loop itself, with 0.002 px of noise, changes its iteration count
  by up to 30 and its feature excursion by 40%, and noise-free it turns a round-off asymmetry into a
  0.25 m sideways excursion. No run can agree with another more closely than that, whatever the
  detector (in the image loop the sideways mode shows from iteration 5 on t1, 17 on t2). So: (1)
  same halt (success) with the true error < 1 px; (2) the same first steps, before the
  perturbation is amplified: the camera within 2 mm and 0.2 deg of the feature loop's for
  iterations 0 to 3 (a wrong corner order, pixel convention, depth or sign would be off by far
  more); (3) the path no worse than the feature loop's worst of 200 episodes with 0.02 px of white
  noise on every coordinate (the scale of the detector's error in the loop, measured here: RMS
  below 0.01 px, max below 0.1 px), with 5% margin, for the iterations and each excursion.
"""

import json
import math

import numpy as np
import pytest

from vs_core.engine import RESULT_COLUMNS
from vs_core.geometry import rotation_angle
from vs_graph.convert import period_ns
from vs_orchestrator import batch
from vs_orchestrator.config import Episode
from vs_orchestrator.image_loop import COUNTS, ImageEpisode, run_episode

pytestmark = pytest.mark.system

UNSATURATED = {"max_linear_speed": math.inf, "max_angular_speed": math.inf}
CASES = [("ibvs", "t1", 30.0), ("ibvs", "t2", -0.5), ("pcsh", "t1", 30.0), ("pcsh", "t2", -0.5)]
ENVELOPE_NOISE_PX = 0.02
ENVELOPE_TRIALS = 200
METRICS = ("max_camera_excursion_m", "max_feature_excursion_px", "max_camera_rotation_deg")


def feature_loop(method, task, value, noise_px=0.0, trials=1):
    """Rows of the batch engine (the feature-level loop) for ``trials`` episodes."""
    return batch.run_episodes([Episode(method, task, value, noise_px, "true", i) for i in range(trials)], 0)


def feature_path(method, task, value):
    """Camera poses (K+1, 4, 4) of the noise-free feature loop."""
    results = batch.run_group([Episode(method, task, value, 0.0, "true", 0)], 0, record=True)
    poses = results.trajectory.poses[:, 0]
    return poses[np.isfinite(poses[:, 0, 0])]


def test_the_harness_on_the_simulators_features_is_the_batch_engine(ros_domain_id):
    """Same nodes, features from the simulator: the batch engine's episode, to the last digit."""
    result = run_episode(ImageEpisode("pcsh", "t1", 30.0, features="sim", controller=UNSATURATED))
    reference = feature_loop("pcsh", "t1", 30.0)[0]
    assert result.row["halt_reason"] == reference["halt_reason"] == "success"
    assert result.row["iterations"] == reference["iterations"]
    for name in ("final_error_px", "final_error_true_px", *METRICS):
        assert result.row[name] == pytest.approx(reference[name], rel=1e-9, abs=1e-12), name
    np.testing.assert_allclose(result.poses, feature_path("pcsh", "t1", 30.0), atol=1e-12)


@pytest.mark.parametrize("method,task,value", CASES)
def test_image_loop_converges_close_to_the_feature_loop(method, task, value, ros_domain_id, record_property):
    result = run_episode(ImageEpisode(method, task, value, controller=UNSATURATED))
    row = result.row
    reference = feature_loop(method, task, value)[0]
    error = result.features_measured - result.features_true
    record_property("image_loop", row)
    record_property("feature_loop", reference)
    print(f"\n{method} {task} {value:g}: image loop {row['iterations']} it, feature loop {reference['iterations']} it; "
          f"detector error RMS {np.sqrt(np.mean(error ** 2)):.4f} px, max {np.abs(error).max():.4f} px; "
          f"{result.steps_per_s:.0f} steps/s")
    # Every measurement came from a detection, close to the simulator's exact projection.
    assert all(code == 0 for _, code in result.detector_codes)
    assert np.sqrt(np.mean(error ** 2)) < 0.01 and np.abs(error).max() < 0.1
    assert row["halt_reason"] == reference["halt_reason"] == "success"
    assert row["final_error_true_px"] < 1.0
    path = feature_path(method, task, value)
    if method == "ibvs":
        assert abs(row["iterations"] - reference["iterations"]) <= 2
        assert row["max_camera_excursion_m"] == pytest.approx(reference["max_camera_excursion_m"], abs=1e-3)
        assert row["max_feature_excursion_px"] == pytest.approx(reference["max_feature_excursion_px"], abs=0.5)
        assert row["max_camera_rotation_deg"] == pytest.approx(reference["max_camera_rotation_deg"], abs=0.2)
        common = min(len(path), len(result.poses))
    else:
        common = 4
        # No worse than the feature loop's worst case with the detector's error as white noise.
        envelope = feature_loop(method, task, value, ENVELOPE_NOISE_PX, ENVELOPE_TRIALS)
        assert row["iterations"] <= 1.05 * max(r["iterations"] for r in envelope)
        for name in METRICS:
            assert row[name] <= 1.05 * max(r[name] for r in envelope), name
    image, feature = result.poses[:common], path[:common]
    assert np.max(np.linalg.norm(image[:, :3, 3] - feature[:, :3, 3], axis=-1)) < 2e-3
    relative = np.swapaxes(image[:, :3, :3], -1, -2) @ feature[:, :3, :3]
    assert np.degrees(np.max(rotation_angle(relative))) < 0.2


def test_image_loop_at_a_fixed_rate(ros_domain_id):
    """Not in lockstep: the simulator ticks at 30 Hz of wall time and integrates the latest twist, the
    camera, detector and controller follow, and the episode converges. How closely it tracks the
    lockstep episode depends on the machine (a twist that misses its tick is applied a tick later),
    so only convergence and the pace are asserted.

    The pace, from the simulator's stamps: measurement 0 is stamped when the episode starts (and sent
    at the first tick after that), measurement k >= 1 when the (k+1)-th tick runs. An rcl timer's
    next tick is due a whole period after the one before and never before the moment it last ran, so
    measurement k is stamped at least (k - 1) periods after measurement 0, however loaded the
    machine; a loop paced by anything faster (lockstep runs at 50-100 steps/s) is not."""
    rate = 30.0
    result = run_episode(ImageEpisode("ibvs", "t1", 30.0, rate_hz=rate, lockstep=False, max_iterations=200))
    assert result.row["halt_reason"] == "success" and result.row["final_error_true_px"] < 1.0
    K = result.row["iterations"]
    assert len(result.stamps) == K + 1 and K > 10
    since_start = result.stamps[1:] - result.stamps[0]
    assert np.all(since_start >= np.arange(K) * period_ns(rate)), since_start


def test_frames_dropped_before_the_detector_are_reported_never_paired_with_other_measurements(ros_domain_id):
    """At a fixed rate, a lossy link drops every third camera image before the detector, which numbers
    the frames it gets as they come. Regression: the metrics node paired features and truth by that
    number, so a noise-free episode reported final_error_true_px 3.37 against a measured 0.93, without
    a word. Paired by stamp, the measured error at the halt is the true one within the detector's
    error, every dropped frame up to the halt is a missed measurement (and the only one), and no
    feature message is left unmatched."""
    result = run_episode(ImageEpisode("ibvs", "t1", 30.0, rate_hz=30.0, lockstep=False, max_iterations=300,
                                      drop_every=3, controller=UNSATURATED))
    row = result.row
    assert row["halt_reason"] == "success"
    assert row["final_error_true_px"] == pytest.approx(row["final_error_px"], abs=0.05)
    assert row["missed_measurements"] == sum(s <= result.stamps[-1] for s in result.dropped) >= 3
    assert row["unmatched_features"] == 0  # (stale_answers: as many frames as the machine delays by 0.25 s)
    paired = np.all(np.isfinite(result.features_measured), axis=(1, 2))
    assert np.count_nonzero(~paired) == row["missed_measurements"]
    assert set(result.stamps[~paired]) <= set(result.dropped)
    error = result.features_measured[paired] - result.features_true[paired]
    assert np.abs(error).max() < 0.1


@pytest.mark.parametrize("method", ["ibvs", "pcsh"])
def test_image_loop_with_pixel_noise_and_blur_converges(method, ros_domain_id):
    """Pixel noise of 4 grey levels and a 0.8 px blur (the accuracy test's noisy images): still
    success, with the detector's error in the loop below 0.1 px RMS."""
    result = run_episode(ImageEpisode(method, "t1", 30.0, noise_sigma=4.0, blur_sigma_px=0.8, controller=UNSATURATED))
    error = result.features_measured - result.features_true
    assert result.row["halt_reason"] == "success" and result.row["final_error_true_px"] < 1.0
    assert np.sqrt(np.mean(error ** 2)) < 0.1
    envelope = feature_loop(method, "t1", 30.0, 0.1, 100)
    assert result.row["iterations"] <= 1.05 * max(r["iterations"] for r in envelope)


def test_an_episode_whose_marker_is_out_of_view_ends_with_no_features(ros_domain_id, tmp_path):
    """t3 at 40 deg: the target is 650 px off the axis, beyond the 1024 px sensor's edge, from the
    start. The detector reports it, publishes nothing, and the episode ends at measurement 0 with
    halt reason no_features (in the row and in the bag's EpisodeResult) instead of waiting forever."""
    import bag_oracle

    result = run_episode(ImageEpisode("ibvs", "t3", 40.0, controller=UNSATURATED), timeout_s=30.0,
                         bag_dir=str(tmp_path / "bags"))
    assert result.row["halt_reason"] == "no_features"
    (bag,) = (tmp_path / "bags").iterdir()
    assert bag_oracle.recorded_result(bag_oracle.read_bag(bag))["halt_reason"] == "no_features"
    assert result.row["iterations"] == 0
    assert result.detector_codes[0][0] == 0 and result.detector_codes[0][1] != 0
    assert len(result.features_measured) == 0


def test_a_bag_directory_that_cannot_be_created_is_an_error_before_any_node_starts(ros_domain_id, tmp_path):
    """Recording that cannot happen is refused at start-up (every bag was lost without a word)."""
    from vs_orchestrator.paths import PathError

    (tmp_path / "bags").write_text("a file\n")
    with pytest.raises(PathError, match=r"bag_dir \S*bags: is a regular file, not a directory"):
        run_episode(ImageEpisode("ibvs", "t1", 30.0), timeout_s=30.0, bag_dir=str(tmp_path / "bags"))


def test_vs_orchestrate_episode_on_the_image_path(capsys):
    """``vs-orchestrate episode --engine graph --features image``, in lockstep and at a fixed rate:
    the results columns (plus the result's counts and steps_per_s), and the lockstep episode close to
    the feature loop's."""
    from vs_orchestrator.cli import main

    base = ["episode", "--method", "ibvs", "--task", "t1", "--value", "30", "--engine", "graph", "--features", "image",
            "--json"]
    assert main(base) == 0
    row = json.loads(capsys.readouterr().out)
    assert list(row) == [c for c in RESULT_COLUMNS if c != "trial"] + list(COUNTS) + ["steps_per_s"]
    assert all(row[c] == 0 for c in COUNTS)
    reference = feature_loop("ibvs", "t1", 30.0)[0]
    assert row["halt_reason"] == "success" and abs(row["iterations"] - reference["iterations"]) <= 2
    assert main(base + ["--fixed-rate", "--rate", "30"]) == 0
    fixed = json.loads(capsys.readouterr().out)
    assert fixed["halt_reason"] == "success" and fixed["final_error_true_px"] < 1.0
    # The image path needs the node graph, and takes its noise in grey levels, not pixels.
    assert main([a for a in base if a not in ("--engine", "graph")]) == 2
    assert "add --engine graph" in capsys.readouterr().err
    assert main(base + ["--noise", "0.5"]) == 2
    assert "--image-noise" in capsys.readouterr().err
