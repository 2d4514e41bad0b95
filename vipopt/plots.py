"""Plots. Each function draws on a given Axes (``ax=``) and never calls ``show()``."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_transmissibility", "transmissibility_limits", "new_figure", "axis_label"]


def new_figure(nrows=1, ncols=1, **kwargs):
    """A figure from the non-interactive backend (safe on machines without a display)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    kwargs.setdefault("figsize", (6.4 * ncols if ncols > 1 else 7.0, 4.2 * nrows))
    kwargs.setdefault("constrained_layout", True)
    return plt.subplots(nrows, ncols, **kwargs)


def plot_transmissibility(freq_hz, transmissibility, ax, label=None, limits=None, **kwargs):
    """Draw |G| against frequency on log axes.

    Parameters
    ----------
    freq_hz, transmissibility : array_like
    ax : matplotlib.axes.Axes
    label : str, optional
    limits : dict, optional
        ``{"isolation_band_min_hz": 100, "max_transmissibility": 0.1, "torque_band_max_hz": 2,
        "max_torque_deviation": 0.1}`` draws the requirement regions.
    """
    ax.loglog(freq_hz, transmissibility, label=label, **kwargs)
    if limits:
        f_iso = limits.get("isolation_band_min_hz")
        if f_iso is not None:
            ax.plot([f_iso, np.max(freq_hz)], [limits["max_transmissibility"]] * 2, "k--", lw=1)
            ax.axvline(f_iso, color="0.6", lw=0.8, ls=":")
        f_tq = limits.get("torque_band_max_hz")
        if f_tq is not None:
            eps = limits["max_torque_deviation"]
            ax.fill_between([np.min(freq_hz), f_tq], 1 - eps, 1 + eps, color="g", alpha=0.12, lw=0)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("transmissibility |G|")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def transmissibility_limits(requirements):
    """The ``limits`` of :func:`plot_transmissibility` from a requirement set."""
    r = requirements
    return {"isolation_band_min_hz": r.isolation_band_min_hz, "max_transmissibility": r.max_transmissibility,
            "torque_band_max_hz": r.torque_band_max_hz, "max_torque_deviation": r.max_torque_deviation}


_UNITS = (("_n_s_per_m", "N s/m"), ("_n_per_m", "N/m"), ("_n_m_s_per_rad", "N m s/rad"),
          ("_n_m_per_rad_s", "N m/(rad s)"), ("_n_m_per_rad", "N m/rad"), ("_kg_m2", "kg m^2"), ("_hz", "Hz"),
          ("_kg", "kg"), ("_db", "dB"), ("_deg", "deg"), ("_m", "m"), ("_per_s", "1/s"))


def axis_label(name):
    """Axis label with the unit from the name's suffix: 'strut stiffness (N/m)'."""
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return f"{name[:-len(suffix)].replace('_', ' ').replace('.', ': ')} ({unit})"
    return name.replace("_", " ").replace(".", ": ")
