"""Every number the seed paper prints as a result, in one cited table.

The seed paper is "Influence of flexible solar arrays on vibration isolation platform of control
moment gyroscopes" (Eqs. 1-15, Table 1, Figs. 4-8). Its design inputs (masses, inertias, joint
coordinates, k, c, PID gains, array frequencies) are not here: they are the defaults of
:mod:`vipopt.design` and the values of ``studies/paper_design.toml``. This table holds only the
results the paper reports, so that studies set ours beside them and nothing else hard-codes
them.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PaperValue", "PAPER", "paper_value"]


@dataclass(frozen=True)
class PaperValue:
    """One printed number.

    Attributes
    ----------
    value : float
        In SI units, or as a ratio (not per cent).
    unit : str
    source : str
        Where the paper prints it.
    """

    value: float
    unit: str
    source: str


PAPER = {
    # Sect. 3.2, first paragraph: corner frequencies of the VIP without arrays (k = 150 kN/m, c = 800 N s/m)
    "corner_freq_min_hz": PaperValue(6.83, "Hz", "Sect. 3.2: corner frequencies 'in the range of 6.83 to 11.5 Hz'"),
    "corner_freq_max_hz": PaperValue(11.5, "Hz", "Sect. 3.2: corner frequencies 'in the range of 6.83 to 11.5 Hz'"),
    "corner_freq_rz_hz": PaperValue(11.5, "Hz", "Sect. 3.2: theta_z corner 11.5 Hz, higher than the others"),
    # Sect. 1 and 3.2: the requirement the VIP is designed to
    "max_transmissibility_above_100hz": PaperValue(0.1, "", "Sect. 3.2: 90 % attenuation above 100 Hz"),
    # Sect. 3.2: bandwidth of the attitude loop 'about 0.5 Hz'
    "attitude_bandwidth_hz": PaperValue(0.5, "Hz", "Sect. 3.2: 'bandwidth ... about 0.5 Hz'"),
    # Fig. 6 discussion, Sect. 3.2 (theta_z, arrays at 1.02 Hz)
    "fig6_unstable_below_damping_ratio": PaperValue(0.001, "", "Sect. 3.2 on Fig. 6: unstable below 0.1 %"),
    "fig6_satisfactory_above_damping_ratio": PaperValue(0.0015, "", "Sect. 3.2 on Fig. 6: satisfactory above 0.15 %"),
    # Table 1: amplitude (gain) margin, phase margin and bandwidth per rotation direction
    "table1_gain_margin_x_db": PaperValue(16.3, "dB", "Table 1, x-rotation"),
    "table1_gain_margin_y_db": PaperValue(14.5, "dB", "Table 1, y-rotation"),
    "table1_gain_margin_z_db": PaperValue(23.7, "dB", "Table 1, z-rotation"),
    "table1_phase_margin_x_deg": PaperValue(72.6, "deg", "Table 1, x-rotation"),
    "table1_phase_margin_y_deg": PaperValue(74.0, "deg", "Table 1, y-rotation"),
    "table1_phase_margin_z_deg": PaperValue(73.6, "deg", "Table 1, z-rotation"),
    "table1_bandwidth_x_hz": PaperValue(0.480, "Hz", "Table 1, x-rotation"),
    "table1_bandwidth_y_hz": PaperValue(0.540, "Hz", "Table 1, y-rotation"),
    "table1_bandwidth_z_hz": PaperValue(0.525, "Hz", "Table 1, z-rotation"),
    # Sect. 4 on Figs. 7-8: attitude-rate 'magnitude of the attitude stability'
    "jitter_without_vip_rad_s": PaperValue(6.2e-6, "rad/s", "Sect. 4, Fig. 7: without the VIP"),
    "jitter_with_vip_rad_s": PaperValue(3.8e-7, "rad/s", "Sect. 4, Fig. 8: with the VIP"),
    "jitter_ratio": PaperValue(0.061, "", "Sect. 4: the VIP reduces the rate vibration 'to 6.1 %'"),
}


def paper_value(key):
    """The value of a printed number (see :data:`PAPER`)."""
    return PAPER[key].value
