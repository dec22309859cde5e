"""The virtual-time adapter: the ground-station core that ``autoland fly`` runs, flown
against the simulator with no sockets, one trial or a Monte Carlo run of them.

The simulator is the drone and never imports this package; this package imports the
simulator's pure parts (dynamics, sensors, renderer, codecs, faults) and the core.
"""

from ardrone_autoland.bench.links import FaultStats
from ardrone_autoland.bench.runner import BenchSpec, run_bench, run_one, summarize, trial_seed
from ardrone_autoland.bench.trial import (
    TraceSample,
    TrialConfig,
    TrialResult,
    believed_target_m,
    run_trial,
    trial_position_error,
    trial_scenario,
)

__all__ = [
    "BenchSpec",
    "FaultStats",
    "TraceSample",
    "TrialConfig",
    "TrialResult",
    "believed_target_m",
    "run_bench",
    "run_one",
    "run_trial",
    "summarize",
    "trial_position_error",
    "trial_scenario",
    "trial_seed",
]
