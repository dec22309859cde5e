"""The attitude model's acceleration bias, measured against the optical flow.

The attitude model (``EstimatorParams.attitude_model``) predicts the horizontal velocity
from the reported attitude, ``dv/dt = g tan(tilt) - drag v``. A real drone's reported
attitude is off by its IMU's zero (a flat trim on a floor that was not level), and its
thrust by the airframe's asymmetry: both are a constant acceleration ``b`` the model does
not have, about ``g`` times the trim error (0.1 m/s^2 at 10 mrad).

``b`` is observable from the flow alone: over a few seconds, per heading axis,
``v(t) = v0 + S(t) + b t`` where ``S`` integrates the model's acceleration; the flow's own
bias is nearly constant over that time and goes into ``v0``. A least-squares fit of
``(v0, b)`` over the last ``window_s`` of readings gives ``b``.
"""

from __future__ import annotations

import numpy as np

# (time, forward velocity, right velocity, forward model acceleration, right model
# acceleration): heading frame, velocities less the flow bias, accelerations without drag.
Sample = tuple[float, float, float, float, float]


def acceleration_bias(
    samples: tuple[Sample, ...], drag_per_s: float, min_span_s: float
) -> tuple[float, float, float] | None:
    """The (forward, right) acceleration the model misses, m/s^2, and the larger of the
    two fits' standard errors (None: too short)."""
    if len(samples) < 10 or samples[-1][0] - samples[0][0] < min_span_s:
        return None
    a = np.asarray(samples, dtype=np.float64)
    t = a[:, 0] - a[:, 0][0]
    dt = np.diff(t)
    if np.any(dt > 0.5):
        return None  # a gap (link loss, on the ground): the integral would be guesswork
    design = np.column_stack([np.ones_like(t), t])
    # Var(slope) = sigma^2 / sum((t - mean t)^2) for a straight-line fit.
    spread = float(np.sum((t - t.mean()) ** 2))
    out, std = [], 0.0
    for v, acc in ((a[:, 1], a[:, 3]), (a[:, 2], a[:, 4])):
        rate = acc - drag_per_s * v
        s = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)])
        sol, *_ = np.linalg.lstsq(design, v - s, rcond=None)
        residual = v - s - design @ sol
        sigma2 = float(residual @ residual) / (len(t) - 2)
        std = max(std, (sigma2 / spread) ** 0.5)
        out.append(float(sol[1]))
    return out[0], out[1], std
