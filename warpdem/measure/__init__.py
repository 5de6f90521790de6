"""Measurements on simulation output (numpy only; no Warp): flow rate from discharge events
(:mod:`.flow`), force-chain statistics (:mod:`.forcechain`) and the arch rule (:mod:`.arch`)."""

from warpdem.measure.flow import (
    STATUSES,
    DischargeMonitor,
    FlowResult,
    SteadyWindowRule,
    analyze_discharge,
    find_clog,
    recent_rate,
)

__all__ = [
    "STATUSES",
    "DischargeMonitor",
    "FlowResult",
    "SteadyWindowRule",
    "analyze_discharge",
    "find_clog",
    "recent_rate",
]
