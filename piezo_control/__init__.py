"""piezo_control: model, identify and control piezoelectric actuators with hysteresis.

Built on python-control. The plant is the Bouc-Wen model (1)–(2) of the ETSMC paper
(Thorlabs PZS001, Table 1); the controllers are the sliding-mode law (8) and its
event-triggered version (14) with the triggering rule (21).

The public names are imported on first use (PEP 562): ``import piezo_control`` itself
loads neither python-control nor matplotlib, so the command line starts at once.
``from piezo_control import simulate`` and ``piezo_control.simulate`` work as usual.
"""

import importlib
import sys
import types

# first: a quiet Ctrl-C while the command line imports the rest (see _interrupt)
from . import _interrupt  # noqa: F401
from ._version import __version__ as __version__

#: The submodule that defines each public name (imported when the name is first used).
_SUBMODULES = {
    "analysis.theorems": ("Check", "CheckReport", "check_etsmc", "hold_drift",
                          "inter_event_lower_bound", "lipschitz_constant",
                          "observed_hold_drift", "sliding_dynamics", "sliding_settling_time",
                          "ultimate_band"),
    "controllers.baselines": ("BoundaryLayerSMC", "PeriodicSMC", "PIDInverse", "baseline_loop",
                              "boundary_layer_smc_controller", "invert_hysteresis",
                              "periodic_smc_controller", "pid_inverse_controller"),
    "studies.comparison": ("Comparison", "compare"),
    "io.data": ("Record", "read_csv", "read_record", "read_smarthysteresis", "validate_record",
                "write_csv"),
    "analysis.describing": ("BoucWenNonlinearity", "RelayNonlinearity", "chattering_prediction",
                            "simulate_chattering", "smc_switching_tf"),
    "design": ("Design",),
    "engine": ("Policy", "policy_block"),
    "export.ccode": ("CExport", "export_c"),
    "model.hysteresis": ("bouc_wen_jump", "bouc_wen_path", "bouc_wen_rate", "hysteresis_loop"),
    "identification": ("IdentificationResult", "SyntheticData", "default_bounds", "excitation",
                       "identify", "mse_objective", "simulate_output", "synthetic_data"),
    "analysis.linear": ("baseline_open_loops", "branch_margins", "branch_plants", "pid_gains"),
    "analysis.metrics": ("event_metrics", "limit_cycle_amplitude", "long_run_bias",
                         "response_metrics", "settling_time", "steady_state_error",
                         "switching_frequency", "update_rate", "voltage_variation_rate"),
    "studies.montecarlo": ("MonteCarloResult", "monte_carlo", "simulate_batch"),
    "model.params": ("ETSMC", "IDEAL_AMPLIFIER", "PZS001", "PZS001_AMPLIFIER", "Actuator",
                     "BoucWenParams", "DesignWarning", "Mode", "AliasingWarning"),
    "blocks.plant": ("branch_slope", "piezo_plant", "sampled_piezo_plant", "small_signal_tf"),
    "model.reference": ("FunctionReference", "Multisine", "Reference", "Sine", "SmoothStep",
                        "Step"),
    "analysis.robustness": ("RobustnessMargin", "classify_run", "confirm_margin",
                            "robustness_margin", "simulated_margin", "sliding_residual"),
    "sensing.sensor": ("Sensor", "noise_signal", "quantise", "quantiser_block", "run_seed",
                       "sensor_block"),
    "engine.simulation": ("EventResponse", "simulate", "simulate_many"),
    "controllers.smc": ("ETSMCPolicy", "etsmc_controller", "etsmc_loop", "sliding_variable",
                        "smc_controller", "smc_law", "smc_loop", "trigger_fired"),
    "studies.spec": ("Spec",),
    "studies.tuning": ("TuneResult", "box_stages", "tune"),
    "model.uncertainty": ("Stages", "perturbed"),
}
_LAZY = {name: module for module, names in _SUBMODULES.items() for name in names}

__all__ = [
    "Actuator",
    "baseline_loop",
    "baseline_open_loops",
    "bouc_wen_jump",
    "bouc_wen_path",
    "bouc_wen_rate",
    "BoucWenNonlinearity",
    "BoucWenParams",
    "boundary_layer_smc_controller",
    "BoundaryLayerSMC",
    "box_stages",
    "branch_margins",
    "branch_plants",
    "branch_slope",
    "CExport",
    "chattering_prediction",
    "Check",
    "check_etsmc",
    "CheckReport",
    "classify_run",
    "compare",
    "Comparison",
    "confirm_margin",
    "default_bounds",
    "Design",
    "DesignWarning",
    "ETSMC",
    "etsmc_controller",
    "etsmc_loop",
    "ETSMCPolicy",
    "event_metrics",
    "EventResponse",
    "excitation",
    "export_c",
    "FunctionReference",
    "hold_drift",
    "hysteresis_loop",
    "IDEAL_AMPLIFIER",
    "Mode",
    "AliasingWarning",
    "IdentificationResult",
    "identify",
    "inter_event_lower_bound",
    "invert_hysteresis",
    "limit_cycle_amplitude",
    "lipschitz_constant",
    "long_run_bias",
    "monte_carlo",
    "MonteCarloResult",
    "mse_objective",
    "Multisine",
    "noise_signal",
    "observed_hold_drift",
    "periodic_smc_controller",
    "PeriodicSMC",
    "perturbed",
    "pid_gains",
    "pid_inverse_controller",
    "PIDInverse",
    "piezo_plant",
    "Policy",
    "policy_block",
    "PZS001",
    "PZS001_AMPLIFIER",
    "quantise",
    "quantiser_block",
    "read_csv",
    "read_record",
    "read_smarthysteresis",
    "Record",
    "Reference",
    "RelayNonlinearity",
    "response_metrics",
    "robustness_margin",
    "RobustnessMargin",
    "run_seed",
    "sampled_piezo_plant",
    "Sensor",
    "sensor_block",
    "settling_time",
    "simulate",
    "simulate_batch",
    "simulate_chattering",
    "simulate_many",
    "simulate_output",
    "simulated_margin",
    "Sine",
    "sliding_dynamics",
    "sliding_residual",
    "sliding_settling_time",
    "sliding_variable",
    "small_signal_tf",
    "smc_controller",
    "smc_law",
    "smc_loop",
    "smc_switching_tf",
    "SmoothStep",
    "Spec",
    "Stages",
    "steady_state_error",
    "Step",
    "switching_frequency",
    "synthetic_data",
    "SyntheticData",
    "trigger_fired",
    "tune",
    "TuneResult",
    "ultimate_band",
    "update_rate",
    "validate_record",
    "voltage_variation_rate",
    "write_csv",
]


#: Submodules named like a function they define (``piezo_control.simulate`` is the function).
_SHADOWED = frozenset(_LAZY).intersection(_SUBMODULES)


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """The package module: importing a submodule named like a public function (e.g.
    ``piezo_control.simulate``) does not replace the function by the submodule."""

    def __setattr__(self, name, value):
        if name in _SHADOWED and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
