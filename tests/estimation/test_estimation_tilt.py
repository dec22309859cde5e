"""The camera tilt error, from the marker's free pose against the IMU's tilt."""

from __future__ import annotations

import numpy as np
import pytest

from ardrone_autoland.estimation.tilt import TiltParams, TiltSamples, add_residual, tilt_offset

PARAMS = TiltParams()


def _fed(
    residuals: list[tuple[float, float]], applied: tuple[float, float] = (0.0, 0.0)
) -> TiltSamples:
    samples = TiltSamples()
    for r in residuals:
        samples = add_residual(samples, r, applied, PARAMS)
    return samples


def test_the_offset_is_the_median_of_noisy_residuals() -> None:
    rng = np.random.default_rng(3)
    true = (0.012, -0.02)
    noisy = [(true[0] + 0.01 * a, true[1] + 0.01 * b) for a, b in rng.standard_normal((200, 2))]
    # A few misread quads far off do not move a median.
    noisy[::40] = [(0.09, 0.0)] * len(noisy[::40])
    roll, pitch = tilt_offset(_fed(noisy), PARAMS) or (np.nan, np.nan)
    assert roll == pytest.approx(true[0], abs=0.002)
    assert pitch == pytest.approx(true[1], abs=0.002)


def test_too_few_fixes_give_no_offset() -> None:
    samples = _fed([(0.01, 0.01)] * (PARAMS.min_samples - 1))
    assert tilt_offset(samples, PARAMS) is None
    assert tilt_offset(add_residual(samples, (0.01, 0.01), (0.0, 0.0), PARAMS), PARAMS) == (
        0.01,
        0.01,
    )


def test_residuals_are_kept_against_the_raw_imu_tilt() -> None:
    # Once 20 mrad is applied, the fixes' residuals are near 0: the offset stays 20 mrad.
    samples = _fed([(0.02, 0.0)] * PARAMS.min_samples)
    samples = add_residual(samples, (0.0005, 0.0), (0.02, 0.0), PARAMS)
    roll, _ = tilt_offset(samples, PARAMS) or (np.nan, np.nan)
    assert roll == pytest.approx(0.02, abs=1e-3)


def test_wild_and_non_finite_residuals_are_dropped_and_the_window_forgets() -> None:
    samples = _fed([(0.2, 0.0), (float("nan"), 0.0), (0.0, -0.15)])
    assert samples.residuals_rad == ()
    samples = _fed([(0.03, 0.0)] * PARAMS.window + [(-0.01, 0.0)] * PARAMS.window)
    assert len(samples.residuals_rad) == PARAMS.window
    assert tilt_offset(samples, PARAMS) == (-0.01, 0.0)
