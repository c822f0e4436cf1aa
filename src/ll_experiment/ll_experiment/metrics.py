"""The figures of a run from its time series (offline records or a bag's): the position error the
letter reports and the lateral line's error against the truth (Fig. 5)."""

from __future__ import annotations

import math

import numpy as np


def position_metrics(rec: dict[str, np.ndarray]) -> dict[str, float | int | None]:
    """The letter's "mean position error" is undefined there: we report the mean and RMS of the
    planar error norm |eta_d - eta|_xy and the signed mean of the x error (DESIGN.md). Over the
    samples that have both a pose and a reference (a partial recording: `coverage` says how many);
    a figure with no sample to stand on is None, with the `reason`."""
    e = rec["eta_d"][:, :2] - rec["eta"][:, :2]
    norm = np.hypot(e[:, 0], e[:, 1])
    ok = np.isfinite(norm)
    n, used = int(norm.size), int(ok.sum())
    out: dict = {"samples": used, "coverage": used / n if n else 0.0}
    keys = ("mean_error_m", "rms_error_m", "signed_mean_x_error_m", "max_error_m")
    if used == 0:
        out.update({k: None for k in keys}, reason="no sample has both a pose and a reference")
    else:
        nm, ex = norm[ok], e[ok, 0]
        out.update(
            mean_error_m=float(nm.mean()),
            rms_error_m=float(math.sqrt(np.mean(nm**2))),
            signed_mean_x_error_m=float(ex.mean()),
            max_error_m=float(nm.max()),
        )
    th = rec["thrust"]
    with_thrust = np.isfinite(th).all(axis=1)
    out["max_abs_thrust_N"] = float(np.abs(th[with_thrust]).max()) if with_thrust.any() else None
    d = np.abs(rec["tau_request"] - rec["tau_applied"])
    with_both = np.isfinite(d).all(axis=1)
    out["saturated_fraction"] = float(np.mean(d[with_both].max(axis=1) > 1e-6)) if with_both.any() else None
    return out


def lateral_line_metrics(rec: dict[str, np.ndarray]) -> dict[str, float | int | None]:
    """Sway force of the lateral line against the truth (letter Fig. 5). The relative error is
    max|F_y - F_y_hat| / max|F_y| (the letter's 0.78 N and 5.2 % imply a peak |F_y| of 15 N).
    Over the samples that have both (a baseline run's bag, a partial recording: `coverage`)."""
    F, Fh = rec["true_wrench"][:, 1], rec["ll_wrench"][:, 1]
    ok = np.isfinite(F) & np.isfinite(Fh)
    n, used = int(F.size), int(ok.sum())
    out: dict = {"samples": used, "coverage": used / n if n else 0.0}
    if used == 0:
        return {
            **out,
            "max_abs_error_N": None,
            "rms_error_N": None,
            "max_rel_error": None,
            "peak_force_N": None,
            "max_abs_yaw_error_Nm": None,
            "reason": "no sample has both the true and the measured wrench",
        }
    err = F[ok] - Fh[ok]
    peak = float(np.abs(F[ok]).max())
    out.update(
        max_abs_error_N=float(np.abs(err).max()),
        rms_error_N=float(math.sqrt(np.mean(err**2))),
        max_rel_error=float(np.abs(err).max() / peak) if peak > 0 else None,
        peak_force_N=peak,
        max_abs_yaw_error_Nm=float(np.abs(rec["true_wrench"][ok, 5] - rec["ll_wrench"][ok, 5]).max()),
    )
    if peak == 0:
        out["reason"] = "the true sway force is zero throughout: no relative error"
    return out
