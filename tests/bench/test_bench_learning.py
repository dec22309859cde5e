"""What the ground station learns in flight, checked against the simulator's truth: the
command latency (from its own commands and the attitude that follows), the optical-flow
bias (from the marker fixes) and the camera tilt's error (from the marker's free pose)."""

from __future__ import annotations

import math

import pytest

from ardrone_autoland.bench import TrialResult, run_trial
from ardrone_autoland.bench.runner import BenchSpec, trial_setup
from ardrone_autoland.sim.dynamics import DynamicsParams
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.sim.sensors import SensorParams


def _fly(scenario: Scenario, seed: int, **mission: object) -> TrialResult:
    """Trial 0 of `autoland bench --seed SEED` over ``scenario``, with ``[mission]`` extras."""
    spec = BenchSpec(base=scenario, landing={"mission": mission} if mission else {})
    return run_trial(*trial_setup(spec, seed, 0))


@pytest.mark.slow
@pytest.mark.parametrize("latency_s", [0.1, 0.3])
def test_measures_the_command_latency(latency_s: float) -> None:
    scenario = Scenario(video_latency_s=0.1, dynamics=DynamicsParams(command_latency_s=latency_s))
    result = _fly(scenario, 6)
    assert result.success, result.summary()
    assert result.command_latency_s is not None
    # The fit's delay includes the navdata's trip back (a few ms in the simulator); the
    # attitude lag (0.12 s in the model) is fitted on its own.
    assert result.command_latency_s == pytest.approx(latency_s, abs=0.06)
    assert "command_latency_measured" in result.events


@pytest.mark.slow
def test_no_measurement_when_told_not_to() -> None:
    result = _fly(Scenario(video_latency_s=0.1), 6, measure_command_latency=False)
    assert result.command_latency_s is None
    assert "command_latency_measured" not in result.events


@pytest.mark.slow
@pytest.mark.parametrize("bias_states", [True, False], ids=["states", "window"])
def test_learns_the_optical_flow_bias(bias_states: bool) -> None:
    # A strong constant bias (no random walk): the truth to compare with.
    sensors = SensorParams(flow_bias_std_m_s=0.0, flow_bias_offset_m_s=(0.035, -0.025))
    scenario = Scenario(video_latency_s=0.1, sensors=sensors)
    spec = BenchSpec(base=scenario, landing={"estimator": {"bias_states": bias_states}})
    result = run_trial(*trial_setup(spec, 2, 0))
    assert result.success, result.summary()
    assert result.flow_bias_m_s is not None and result.true_flow_bias_m_s is not None
    learned, truth = result.flow_bias_m_s, result.true_flow_bias_m_s
    assert max(abs(t) for t in truth) > 0.01  # there was something to learn
    assert truth == pytest.approx((0.035, -0.025))
    for est, true in zip(learned, truth, strict=True):
        if bias_states:
            # The state weighs the flow at the paper's navdata noise, 0.05-0.1 (m/s)^2:
            # over the ~6 s the marker is in view it learns about half.
            assert 0.45 * abs(true) < est * math.copysign(1.0, true) < 0.8 * abs(true)
        else:
            # A window a second, a third of the way each time: most of the way there.
            assert est == pytest.approx(true, abs=0.3 * abs(true) + 0.003)


@pytest.mark.slow
def test_measures_the_trim_error_in_flight() -> None:
    # Three times the model's trim error: the fit from the velocity response is made (the
    # accuracy against a known trim is tests/estimation/test_estimation_trim.py's), and
    # not without the response fit it depends on.
    scenario = Scenario(video_latency_s=0.1, dynamics=DynamicsParams(trim_error_std_rad=0.012))
    result = _fly(scenario, 6)
    assert result.success, result.summary()
    assert "trim_measured" in result.events
    blind = _fly(scenario, 6, measure_command_latency=False)
    assert "trim_measured" not in blind.events


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "offset_rad", "seed"),
    [
        # The IMU's zero 20 mrad off in theta and -10 in phi (a flat trim on a sloping
        # floor): the camera tilt to add is (phi, -theta).
        (
            Scenario(video_latency_s=0.1, sensors=SensorParams(attitude_offset_rad=(0.02, -0.01))),
            (-0.01, -0.02),
            5,
        ),
        # The camera mounted 2 degrees off about both of its axes.
        (
            Scenario(video_latency_s=0.1, camera_misalignment_rad=(0.035, 0.035)),
            (0.035, 0.035),
            31337,
        ),
    ],
    ids=["imu-zero", "camera-mount"],
)
def test_measures_the_camera_tilt_error_and_lands_closer_for_it(
    scenario: Scenario, offset_rad: tuple[float, float], seed: int
) -> None:
    # Uncorrected, every fix is off by the height times the tilt error.
    errors = {}
    for learn in (True, False):
        spec = BenchSpec(base=scenario, landing={"mission": {"measure_camera_tilt": learn}})
        results = [run_trial(*trial_setup(spec, seed, i)) for i in range(3)]
        assert all(r.success for r in results), [r.summary() for r in results]
        errors[learn] = sum(r.final_error_m for r in results) / len(results)
        for r in results:
            if learn:
                assert r.camera_tilt_offset_rad == pytest.approx(offset_rad, abs=0.002)
                assert "camera_tilt_measured" in r.events
            else:
                assert r.camera_tilt_offset_rad is None
    assert errors[True] < 0.75 * errors[False]


def test_the_bench_reports_the_imu_zero_error_as_a_camera_tilt() -> None:
    from ardrone_autoland.bench.trial import _true_tilt_offset
    from ardrone_autoland.sim.sensors import SensorState

    assert _true_tilt_offset(SensorState(), SensorParams()) is None
    params = SensorParams(attitude_offset_rad=(0.02, -0.01))
    assert _true_tilt_offset(SensorState(), params) == pytest.approx((-0.01, -0.02))
    drawn = SensorState(attitude_offset_rad=(0.001, 0.002))
    assert _true_tilt_offset(drawn, params) == pytest.approx((-0.008, -0.021))
