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
        "rms_roll_error_deg",
        "RMS roll error after the transient (deg)",
    ),
    (
        "rms_yaw_error_deg",
        "RMS yaw error after the transient (deg)",
    ),
    (
        "rms_tilt_from_upright_deg",
        "RMS tilt from upright after the transient (deg)",
    ),
    ("max_abs_roll_error_deg", "largest roll error (deg)"),
    ("max_abs_yaw_error_deg", "largest yaw error (deg)"),
    (
        "max_tilt_from_upright_deg",
        "largest tilt from upright (deg)",
    ),
    ("roll_recovered", "roll recovered"),
    ("yaw_recovered", "yaw recovered"),
    ("recovered_all_axes", "pitch, roll and yaw recovered"),
    (
        "recovery_all_axes_wingbeats",
        "time to recover on every axis (wingbeats)",
    ),
    ("heading_change_deg", "heading change (deg)"),
];
