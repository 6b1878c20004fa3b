"""The robust rigid fit on synthetic correspondences (the core issue's exact-correspondence acceptance)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from partflow.errors import InputError
from partflow.geometry.rigid import (
    RigidFitOptions,
    fit_rigid,
    make_transform,
    pose_error,
    rotation_angle_deg,
    weighted_kabsch,
)
from partflow.geometry.trajectory import accumulate, apply_motion, densify, screw_interpolate


def _random_motion(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_transform(Rotation.random(random_state=seed).as_matrix(), rng.normal(scale=0.1, size=3))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_fit_with_noise_and_30_percent_outliers_is_within_1mm_and_half_degree(seed):
    rng = np.random.default_rng(seed)
    src = rng.uniform(-0.1, 0.1, size=(150, 3)) + [0.4, 0.1, 0.9]
    truth = _random_motion(seed)
    dst = src @ truth[:3, :3].T + truth[:3, 3] + rng.normal(scale=0.001, size=src.shape)
    outliers = rng.permutation(len(src))[: int(0.3 * len(src))]
    dst[outliers] += rng.uniform(0.03, 0.3, size=(len(outliers), 3)) * rng.choice([-1, 1], size=(len(outliers), 3))
    fit = fit_rigid(src, dst)
    dt, dr = pose_error(fit.transform, truth, reference_point=src.mean(axis=0))
    assert dt < 0.001 and dr < 0.5
    assert fit.num_inliers >= 0.65 * len(src)
    assert fit.rmse < 0.003


def test_plain_kabsch_is_exact_on_exact_data():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    truth = _random_motion(3)
    dst = src @ truth[:3, :3].T + truth[:3, 3]
    np.testing.assert_allclose(weighted_kabsch(src, dst), truth, atol=1e-9)


def test_outliers_would_break_plain_kabsch():
    """The robust fit is needed: the same data through unweighted Kabsch misses by centimetres."""
    rng = np.random.default_rng(5)
    src = rng.uniform(-0.1, 0.1, size=(100, 3))
    truth = _random_motion(5)
    dst = src @ truth[:3, :3].T + truth[:3, 3]
    dst[:30] += 0.2
    plain = pose_error(weighted_kabsch(src, dst), truth, src.mean(0))
    robust = pose_error(fit_rigid(src, dst).transform, truth, src.mean(0))
    assert plain[0] > 0.02
    assert robust[0] < 1e-6


def test_fit_rejects_too_few_or_bad_points():
    with pytest.raises(InputError, match="at least 3"):
        fit_rigid(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="NaN"):
        fit_rigid(np.full((5, 3), np.nan), np.zeros((5, 3)))
    with pytest.raises(InputError, match="matching"):
        fit_rigid(np.zeros((5, 3)), np.zeros((4, 3)))


def test_composition_follows_p_n_equals_t_n_p_n_minus_1():
    steps = [_random_motion(i) for i in range(4)]
    p0 = _random_motion(99)
    poses = apply_motion(p0, steps)
    disp = accumulate(steps)
    for n in range(1, 5):
        np.testing.assert_allclose(poses[n], steps[n - 1] @ poses[n - 1], atol=1e-12)
        np.testing.assert_allclose(poses[n], disp[n] @ p0, atol=1e-12)


def test_screw_interpolation_follows_a_hinge_arc():
    """Half way along a 90 deg hinge rotation, the point stays on the circle (a straight line would cut inside)."""
    hinge = np.eye(4)
    hinge[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    handle = np.eye(4)
    handle[:3, 3] = [0.5, 0, 0]  # 50 cm from the hinge axis
    end = hinge @ handle
    mid = screw_interpolate(handle, end, 0.5)
    assert np.linalg.norm(mid[:2, 3]) == pytest.approx(0.5, abs=1e-9)
    assert np.linalg.norm((handle[:3, 3] + end[:3, 3]) / 2) < 0.36
    dense = densify(np.stack([handle, end]), max_step_m=0.05, max_step_deg=5)
    assert len(dense) >= 19
    np.testing.assert_allclose(dense[-1], end, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), s=st.floats(0.0, 1.0))
def test_closed_form_screw_interpolation_matches_matrix_exp_log(seed, s):
    from scipy.linalg import expm, logm

    a, b = _random_motion(seed), _random_motion(seed + 1)
    delta = b @ np.linalg.inv(a)
    if np.rad2deg(Rotation.from_matrix(delta[:3, :3]).magnitude()) > 170:  # logm's principal branch is ill-posed there
        return
    reference = np.real(expm(s * np.real(logm(delta)))) @ a
    np.testing.assert_allclose(screw_interpolate(a, b, s), reference, atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_lifting_noise_on_a_small_translated_part_is_not_read_as_a_rotation(seed):
    """Thirty points of a 2 cm stem with 3 mm noise, translated 1 cm: the relative rotation evidence keeps the fit a
    pure translation; a real 15 deg turn of the same points is kept."""
    rng = np.random.default_rng(seed)
    src = rng.uniform(-0.01, 0.01, size=(30, 3)) * [1.0, 3.0, 1.0] + [0.1, 0.7, 0.1]
    options = RigidFitOptions(rotation_evidence_m=0.001, rotation_evidence_fraction=0.4)
    moved = src + [0.0, 0.01, 0.0] + rng.normal(scale=0.003, size=src.shape)
    assert rotation_angle_deg(fit_rigid(src, moved, options).transform) == 0.0
    turn = make_transform(Rotation.from_euler("z", 15, degrees=True).as_matrix(), [0.0, 0.0, 0.0])
    centre = src.mean(axis=0)
    turned = (src - centre) @ turn[:3, :3].T + centre + rng.normal(scale=0.0005, size=src.shape)
    assert rotation_angle_deg(fit_rigid(src, turned, options).transform) > 10.0
