//! The summary metrics a sweep records for each point: the metric columns of `results.csv`,
//! which the sweep file's checks (axis names, heatmap metrics) and the results table both
//! name. A leaf: it imports nothing of the sweep.

/// The summary metrics in `results.csv`, with their units.
pub const METRICS: &[(&str, &str)] = &[
    (
        "rms_pitch_error_deg",
        "RMS pitch error after the transient (deg)",
    ),
    ("stayed_upright", "stayed upright"),
    ("recovered", "recovered"),
    ("recovery_wingbeats", "time to recover (wingbeats)"),
    ("altitude_lost_m", "altitude lost (m)"),
    ("max_abs_pitch_error_deg", "largest pitch error (deg)"),
    ("final_pitch_error_deg", "final pitch error (deg)"),
    ("final_horizontal_drift_m", "horizontal drift (m)"),
    ("wingbeats_simulated", "wingbeats simulated"),
    (
        "applied_delay_wingbeats_min",
        "shortest delay a command acted with (wingbeats)",
    ),
    (
        "applied_delay_wingbeats_max",
        "longest delay a command acted with (wingbeats)",
    ),
    (
        "delay_raised_measurements",
        "commands that acted later than asked",
    ),
];
