"""The per-trial table a run prints: one header, one row per trial (run.json's metrics)."""

from __future__ import annotations

COLUMNS = [("phase", "{:<16}"), ("trial", "{:>3}"), ("t_end", "{:>7.1f}"), ("rms_tracking_error", "{:>9.2e}"),
           ("max_tracking_error", "{:>9.2e}"), ("rms_force_error", "{:>8.3f}"), ("peak_force", "{:>8.1f}"),
           ("mean_E_e", "{:>9.3g}"), ("center_error", "{:>9.2e}"), ("radius_error", "{:>9.2e}")]


def format_header() -> str:
    names = ["phase", "k", "t_end[s]", "rms_e[m]", "max_e[m]", "rms_dF[N]", "peak_F[N]", "mean_E_e", "e_oc[m]",
             "e_r[m]"]
    widths = [16, 3, 7, 9, 9, 8, 8, 9, 9, 9]
    return " ".join(f"{n:>{w}}" if i else f"{n:<{w}}" for i, (n, w) in enumerate(zip(names, widths)))


def format_row(m: dict) -> str:
    out = []
    for key, fmt in COLUMNS:
        val = m.get(key)
        if val is None:
            width = int("".join(ch for ch in fmt.split(":")[1].split(".")[0] if ch.isdigit()) or 8)
            out.append(" " * (width - 1) + "-")
        else:
            out.append(fmt.format(val))
    return " ".join(out)
