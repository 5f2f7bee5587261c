"""piezo_control: model, identify and control piezoelectric actuators with hysteresis.

Built on python-control. The plant is the Bouc-Wen model (1)–(2) of the ETSMC paper
(Thorlabs PZS001, Table 1); the controllers are the sliding-mode law (8) and its
event-triggered version (14) with the triggering rule (21).
"""

# first: a quiet Ctrl-C while the command line imports the rest (see _interrupt)
from . import _interrupt  # noqa: F401
from .analysis import (
    Check,
    CheckReport,
    check_etsmc,
    hold_drift,
    inter_event_lower_bound,
    lipschitz_constant,
    observed_hold_drift,
    sliding_dynamics,
    sliding_settling_time,
    ultimate_band,
)
from .baselines import (
    BoundaryLayerSMC,
    PeriodicSMC,
    PIDInverse,
    baseline_loop,
    boundary_layer_smc_controller,
    invert_hysteresis,
    periodic_smc_controller,
    pid_inverse_controller,
)
from .compare import Comparison, compare
from .data import Record, read_csv, read_record, read_smarthysteresis, validate_record, write_csv
from .describing import (
    BoucWenNonlinearity,
    RelayNonlinearity,
    chattering_prediction,
    simulate_chattering,
    smc_switching_tf,
)
from .engine import Policy, policy_block
from .export import CExport, export_c
from .hysteresis import bouc_wen_jump, bouc_wen_path, bouc_wen_rate, hysteresis_loop
from .identify import (
    IdentificationResult,
    SyntheticData,
    default_bounds,
    excitation,
    identify,
    mse_objective,
    simulate_output,
    synthetic_data,
)
from .linear import baseline_open_loops, branch_margins, branch_plants, pid_gains
from .metrics import (
    event_metrics,
    limit_cycle_amplitude,
    long_run_bias,
    response_metrics,
    settling_time,
    steady_state_error,
    switching_frequency,
    update_rate,
    voltage_variation_rate,
)
from .montecarlo import MonteCarloResult, monte_carlo, simulate_batch
from .params import (
    ETSMC,
    IDEAL_AMPLIFIER,
    PZS001,
    PZS001_AMPLIFIER,
    Actuator,
    BoucWenParams,
    DesignWarning,
)
from .plant import branch_slope, piezo_plant, sampled_piezo_plant, small_signal_tf
from .reference import FunctionReference, Multisine, Reference, Sine, SmoothStep, Step
from .robustness import (
    RobustnessMargin,
    classify_run,
    confirm_margin,
    robustness_margin,
    simulated_margin,
    sliding_residual,
)
from .sensing import Sensor, noise_signal, quantise, quantiser_block, run_seed, sensor_block
from .simulate import EventResponse, simulate, simulate_many
from .smc import (
    ETSMCPolicy,
    etsmc_controller,
    etsmc_loop,
    sliding_variable,
    smc_controller,
    smc_law,
    smc_loop,
    trigger_fired,
)
from .uncertainty import Stages, perturbed

__version__ = "0.1.0"

__all__ = [
    "BoucWenParams",
    "PZS001",
    "ETSMC",
    "DesignWarning",
    "Actuator",
    "IDEAL_AMPLIFIER",
    "PZS001_AMPLIFIER",
    "bouc_wen_rate",
    "bouc_wen_jump",
    "bouc_wen_path",
    "hysteresis_loop",
    "piezo_plant",
    "sampled_piezo_plant",
    "small_signal_tf",
    "branch_slope",
    "smc_law",
    "sliding_variable",
    "trigger_fired",
    "ETSMCPolicy",
    "export_c",
    "CExport",
    "Policy",
    "policy_block",
    "smc_controller",
    "etsmc_controller",
    "smc_loop",
    "etsmc_loop",
    "Reference",
    "Step",
    "Sine",
    "SmoothStep",
    "Multisine",
    "FunctionReference",
    "simulate",
    "simulate_many",
    "simulate_batch",
    "monte_carlo",
    "MonteCarloResult",
    "perturbed",
    "Stages",
    "Sensor",
    "quantise",
    "noise_signal",
    "quantiser_block",
    "sensor_block",
    "run_seed",
    "EventResponse",
    "settling_time",
    "steady_state_error",
    "event_metrics",
    "response_metrics",
    "long_run_bias",
    "limit_cycle_amplitude",
    "switching_frequency",
    "update_rate",
    "voltage_variation_rate",
    "lipschitz_constant",
    "ultimate_band",
    "inter_event_lower_bound",
    "hold_drift",
    "observed_hold_drift",
    "sliding_dynamics",
    "sliding_settling_time",
    "check_etsmc",
    "robustness_margin",
    "RobustnessMargin",
    "sliding_residual",
    "classify_run",
    "simulated_margin",
    "confirm_margin",
    "CheckReport",
    "Check",
    "branch_plants",
    "branch_margins",
    "pid_gains",
    "baseline_open_loops",
    "BoucWenNonlinearity",
    "RelayNonlinearity",
    "smc_switching_tf",
    "chattering_prediction",
    "simulate_chattering",
    "PeriodicSMC",
    "BoundaryLayerSMC",
    "PIDInverse",
    "invert_hysteresis",
    "periodic_smc_controller",
    "boundary_layer_smc_controller",
    "pid_inverse_controller",
    "baseline_loop",
    "compare",
    "Comparison",
    "identify",
    "IdentificationResult",
    "simulate_output",
    "mse_objective",
    "synthetic_data",
    "SyntheticData",
    "excitation",
    "default_bounds",
    "Record",
    "read_csv",
    "write_csv",
    "read_smarthysteresis",
    "read_record",
    "validate_record",
]
