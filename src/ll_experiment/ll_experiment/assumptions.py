"""The small study that says which assumption moves each figure (docs/reproduction.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ll_control.core.controllers import CONTROLLERS, ControllerSettings, PdGains, pd_gains_for_bandwidth
from ll_sim.core.simulator import AttitudeMotion

from .loop import run_offline
from .metrics import lateral_line_metrics, position_metrics
from .scenario import Scenario


@dataclass
class Variant:
    label: str
    controller: str
    scenario: Scenario
    question: str


def variants(base: Scenario) -> list[Variant]:
    v = base.vehicle()
    out = []
    for c in CONTROLLERS:
        out.append(
            Variant(
                "eq. 14 as printed: drag (1/2) rho R",
                c,
                base.with_(vehicle_overrides={"crossflow_drag_factor": 0.5}),
                "the letter's eq. 14 halves the cross-flow drag of eq. 13/16",
            )
        )
        out.append(Variant("RK4 step halved (2 substeps)", c, base.with_(substeps=2), "time-step convergence"))
        out.append(Variant("control period 5 ms", c, base.with_(control_period=0.005), "control-rate sensitivity"))
    for c in ("rise_ll", "rise_baseline"):
        out.append(
            Variant(
                "start on the trajectory (nu(0) = nu_d(0))",
                c,
                base.with_(start="on_trajectory"),
                "the letter does not give the initial state",
            )
        )
    out.append(
        Variant(
            "baseline damping estimates start at zero",
            "rise_baseline",
            base.with_(controller=ControllerSettings(baseline_nominal_damping=False)),
            "what the baseline is told a priori",
        )
    )
    for fr, fp in ((1.0, 0.2), (0.2, 1.0)):
        out.append(
            Variant(
                f"rolling +-10 deg at {fr} Hz, pitching +-5 deg at {fp} Hz",
                "rise_ll",
                base.with_(attitude=AttitudeMotion(math.radians(10.0), fr, math.radians(5.0), fp)),
                "the head of a vehicle that is not level (imu/data's attitude removes it)",
            )
        )
    for fit in ("linear", "quartic"):
        out.append(
            Variant(
                f"axial fit '{fit}'",
                "rise_ll",
                base.with_(axial_fit=fit),
                "the letter's fitted a1(x) against [39]'s linear interpolation",
            )
        )
    out.append(
        Variant(
            "sensors noise-free",
            "rise_ll",
            base.with_(sensor_overrides={"noise_std": 0.0, "bias_std": 0.0, "resolution": 0.0}),
            "the fit's own error",
        )
    )
    out.append(
        Variant(
            "sensor noise 3 Pa, bias 1.5 Pa",
            "rise_ll",
            base.with_(sensor_overrides={"noise_std": 3.0, "bias_std": 1.5}),
            "the sensor model the letter does not give",
        )
    )
    for w in (0.35, 1.0, 2.0):
        out.append(
            Variant(
                f"PD bandwidth {w} rad/s",
                "pd_ll",
                base.with_(controller=ControllerSettings(pd=pd_gains_for_bandwidth(v, w))),
                "the unknown PD gains of [39] (default 0.5 rad/s)",
            )
        )
    out.append(
        Variant(
            "PD with K_p = K_s alpha, K_d = K_s",
            "pd_ll",
            base.with_(controller=ControllerSettings(pd=PdGains((25.0, 25.0, 25.0), (25.0, 25.0, 25.0)))),
            "the RISE law's proportional part alone",
        )
    )
    return out


def run_variant(var: Variant) -> dict:
    rec = run_offline(var.controller, var.scenario)
    return {
        "label": var.label,
        "controller": var.controller,
        "question": var.question,
        **{
            k: v
            for k, v in position_metrics(rec).items()
            if k in ("mean_error_m", "rms_error_m", "signed_mean_x_error_m")
        },
        "ll_max_abs_error_N": lateral_line_metrics(rec)["max_abs_error_N"],
        "ll_max_rel_error": lateral_line_metrics(rec)["max_rel_error"],
    }


def study_table(rows: list[dict], default: dict) -> str:
    out = [
        "| variant | controller | mean (cm) | RMS (cm) | RMS vs default | LL max error (N) | LL rel. (%) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        d = default["controllers"][r["controller"]]["rms_error_m"]
        out.append(
            f"| {r['label']} | {r['controller']} | {r['mean_error_m'] * 100:.2f} | {r['rms_error_m'] * 100:.2f} | "
            f"{(r['rms_error_m'] / d - 1) * 100:+.2f} % | {r['ll_max_abs_error_N']:.3f} | {r['ll_max_rel_error'] * 100:.2f} |"
        )
    return "\n".join(out)
