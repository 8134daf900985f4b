"""Every number of the paper's Tables I–V and its mixed-effects model, once (``shared/PAPER.md``).

Units: policy tracking (Tables I, II) RMSE in rad, latency and rise time in s, overshoot in %
of the amplitude; ω in rad per control step (0.04 s, the reading that fits the paper's
latencies). Device torque (Tables IV, V): A in N·m, ω in rad/s, RMSE in N·m, latency and rise
time in s, overshoot in %. Table III: fit counts per subject (A–E) and scene.
"""
from __future__ import annotations

#: Tables I and II: (waveform, A rad, ω rad/step) and the paper's numbers.
POLICY_TRACKING_ROWS: tuple[dict, ...] = (
    {"waveform": "sine", "amplitude": 0.25, "omega": 0.1, "paper": {"rmse": 0.0650, "latency": 0.0629}},
    {"waveform": "sine", "amplitude": 0.25, "omega": 0.05, "paper": {"rmse": 0.0370, "latency": 0.0373}},
    {"waveform": "sine", "amplitude": 0.50, "omega": 0.1, "paper": {"rmse": 0.1218, "latency": 0.0905}},
    {"waveform": "sine", "amplitude": 0.50, "omega": 0.05, "paper": {"rmse": 0.0733, "latency": 0.0698}},
    {"waveform": "square", "amplitude": 0.25, "omega": 0.1,
     "paper": {"rmse": 0.1357, "overshoot": 2.1047, "rise_time": 0.2197}},
    {"waveform": "square", "amplitude": 0.50, "omega": 0.1,
     "paper": {"rmse": 0.3651, "overshoot": 9.2565, "rise_time": 0.5421}},
)
#: Table I conditions (A rad, ω rad/step), in the paper's order.
POLICY_SINE: tuple[tuple[float, float], ...] = tuple(
    (r["amplitude"], r["omega"]) for r in POLICY_TRACKING_ROWS if r["waveform"] == "sine")
#: Table II conditions (A rad, ω rad/step).
POLICY_SQUARE: tuple[tuple[float, float], ...] = tuple(
    (r["amplitude"], r["omega"]) for r in POLICY_TRACKING_ROWS if r["waveform"] == "square")

#: Table IV (sine torque): (A N·m, ω rad/s) -> (RMSE N·m, latency s).
TABLE_IV: dict[tuple[float, float], tuple[float, float]] = {
    (0.015, 8.0): (0.0021, 0.0126), (0.015, 16.0): (0.0058, 0.0239),
    (0.030, 8.0): (0.0081, 0.0253), (0.030, 16.0): (0.0095, 0.0174),
}
#: Table V (square torque): (A N·m, ω rad/s) -> (RMSE N·m, overshoot %, rise time s).
TABLE_V: dict[tuple[float, float], tuple[float, float, float]] = {
    (0.010, 5.0): (0.0043, 27.38, 0.0979), (0.020, 5.0): (0.0140, 11.16, 0.2262),
}

#: Table III: (scene, feedback) -> fit counts of subjects A–E.
TABLE_III: dict[tuple[str, str], list[int]] = {
    ("discrete", "on"): [573, 597, 593, 569, 602],
    ("discrete", "off"): [577, 619, 558, 494, 584],
    ("continuous", "on"): [441, 488, 558, 506, 529],
    ("continuous", "off"): [378, 482, 518, 424, 552],
}
#: The paper's linear mixed-effects model (score ~ feedback + scene, random intercept per subject).
MIXED_MODEL = {"feedback": {"beta": 26.98, "se": 12.46, "p": 0.030}}
