"""One line per metrics-JSON key, as the reports (Markdown, PNG, HTML) print it beside the value.

The full definitions (windows, samples, units) are in ``groundstation.metrics``' docstring;
every key ``compute_metrics`` returns has a line here
(``tests/unit/test_metrics_mutants.py`` checks it).
"""

from __future__ import annotations

__all__ = ["DEFINITIONS"]

DEFINITIONS: dict[str, str] = {
    "valid": "the flight did what its scenario declares ([expect]); else invalid_reasons say why",
    "mission_completed": "the autopilot reported the mission's last item reached",
    "completed": "ran to its end without a crash or a dead process",
    "rms_tracking_error_m": "RMS 3-D truth - target in effect, every sample, take-off command "
    "to end",
    "max_tracking_error_m": "largest 3-D truth - target, same samples",
    "payload_overshoot_pct": "100 (peak alt within 15 s of release - set-point) / set-point",
    "fault_max_alt_loss_m": "largest drop below the altitude set-point within 15 s of the fault",
    "fault_recovery_s": "fault to back inside 5 cm for 2 s; None if the band was never left",
    "fault_detections": "the autopilot's onboard fault announcements (FTC_EST_EN; 'motor N at' "
    "/ 'all motors at' STATUSTEXTs, one a fault): with no fault in the scenario, each is a "
    "false alarm",
    "fault_detected_delay_s": "the emulator's fault to the autopilot's first finding (vehicle s, "
    "each at the t= its text gives)",
    "fault_motor_isolated": "the motor the first finding names, 0 for all four",
    "fault_effectiveness_est": "the effectiveness the first announcement gives (0..1; a fault "
    "is announced once, 0.5 s after it was first found, with the estimate refined by then)",
    "authority_losses": "the autopilot's 'authority lost:' STATUSTEXTs (AUTH_EN): with no "
    "fault beyond authority in the scenario, each is a false alarm",
    "descent_max_rate_m_s": "largest truth descent rate, first 'authority lost' to touchdown "
    "(truth alt <= 0.05 m)",
    "touchdown_rate_m_s": "mean truth descent rate over the 0.1 s before that touchdown",
    "touchdown_tilt_rad": "largest truth tilt in the second after that touchdown",
    "steady_state_offset_m": "|mean altitude error| over every sample of the hold windows",
    "max_tilt_rad": "largest truth tilt (thrust axis from vertical), take-off command to end",
    "hover_max_tilt_rad": "largest truth tilt in the hold windows",
    "pwm_min": "smallest armed motor duty (clamped to 0.06..0.1 by construction)",
    "pwm_max": "largest armed motor duty",
    "duty_saturation_pct": "share of flying ticks whose allocation cut the request or sat at a "
    "duty bound, before the clamp",
    "soft_fallback_pct": "share of outer-loop steps whose hard output bounds were infeasible "
    "and were solved soft (Eq. 2.35)",
    "hover_thrust_std_n": "largest per-hold-window std of the total commanded thrust (Eq. 3.7)",
    "constraint_violations": "truth samples with |roll| or |pitch| beyond the envelope",
    "floor_contacts_in_flight": "emulator floor-contact events in flight",
    "qp_solve_us_p50": "median QP time of an MPC step (all axes), every QP_US sample from the "
    "first one above 0 (before the first MPC step it is 0: no QP has run); None without a QP",
    "qp_solve_us_p99": "99th percentile of the same",
    "tick_us_p99": "99th percentile of TICK_US (every tick in the scenarios: TELEM_CTL_HZ 100)",
    "takeoff_command_s": "vehicle time of the autopilot's take-off text (start of the windows)",
    "sim_time_s": "the last vehicle time in the recording",
    "messages_recorded": "messages in the recording",
    "wall_time_s": "the run's wall time, the children's start-up included",
    "speed_x_realtime": "vehicle time flown / wall_time_s: how fast this machine flew it (a "
    "timing figure, not a property of the flight)",
}
