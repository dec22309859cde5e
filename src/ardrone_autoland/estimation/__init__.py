"""estimation layer: the paper's Kalman filter, eq. 10's rotation, eq. 27's altitude
fusion and the lag buffer that fuses late video fixes at their capture time."""

from ardrone_autoland.estimation.fusion import (
    Estimate,
    EstimatorParams,
    EstimatorState,
    NavReading,
    VisionFix,
    estimate_at,
    fuse_altitude,
    fuse_navdata,
    fuse_vision,
    initial_estimator,
    world_velocity,
)
from ardrone_autoland.estimation.kalman import (
    KalmanParams,
    KalmanState,
    heading_map,
    predict,
    transition,
    update,
    update_navdata,
    update_velocity,
    update_vision,
)

__all__ = [
    "Estimate",
    "EstimatorParams",
    "EstimatorState",
    "KalmanParams",
    "KalmanState",
    "NavReading",
    "VisionFix",
    "estimate_at",
    "fuse_altitude",
    "fuse_navdata",
    "fuse_vision",
    "heading_map",
    "initial_estimator",
    "predict",
    "transition",
    "update",
    "update_navdata",
    "update_velocity",
    "update_vision",
    "world_velocity",
]
