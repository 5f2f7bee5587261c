"""piezo_control: model, identify and control piezoelectric actuators with hysteresis.

Built on python-control. The plant is the Bouc-Wen model (1)–(2) of the ETSMC paper
(Thorlabs PZS001, Table 1); the controllers are the sliding-mode law (8) and its
event-triggered version (14) with the triggering rule (21).
"""

from .hysteresis import bouc_wen_jump, bouc_wen_path, bouc_wen_rate, hysteresis_loop
from .params import ETSMC, PZS001, BoucWenParams, DesignWarning
from .control import (
    etsmc_controller,
    etsmc_loop,
    sliding_variable,
    smc_controller,
    smc_law,
    smc_loop,
    trigger_fired,
)
from .metrics import event_metrics, response_metrics, settling_time, steady_state_error
from .plant import branch_slope, piezo_plant, sampled_piezo_plant, small_signal_tf
from .reference import FunctionReference, Multisine, Reference, Sine, SmoothStep, Step
from .simulate import EventResponse, simulate

__version__ = "0.1.0"

__all__ = [
    "BoucWenParams",
    "PZS001",
    "ETSMC",
    "DesignWarning",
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
    "EventResponse",
    "settling_time",
    "steady_state_error",
    "event_metrics",
    "response_metrics",
]
