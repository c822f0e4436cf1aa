"""The letter's Fig. 4-6 from the runs' time series (offline records or the graph's recordings)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ll_control.core.controllers import CONTROLLERS


def plots(records: dict[str, dict[str, np.ndarray]], out_dir: Path, flow=None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    paths = []
    # Fig. 4: the background flow at t = 0 and the desired trajectory.
    if flow is not None:
        x0, x1, y0, y1 = -1.5, 1.5, -0.8, 0.8
        field = getattr(flow, "field", None)
        if field is not None:  # a gridded flow: drawn where it has data
            g = field.grid
            x0, x1, y0, y1 = max(x0, g.x[0]), min(x1, g.x[-1]), max(y0, g.y[0]), min(y1, g.y[-1])
        x = np.linspace(x0, x1, 61)
        y = np.linspace(y0, y1, 33)
        X, Y = np.meshgrid(x, y)
        f = flow.sample(X, Y, 0.0)
        fig, ax = plt.subplots(figsize=(8, 4.2))
        speed = np.hypot(f.u, f.v)
        ax.streamplot(x, y, f.u, f.v, color=speed, cmap="viridis", density=1.2, linewidth=0.8)
        ax.quiver(X[::3, ::3], Y[::3, ::3], f.u[::3, ::3], f.v[::3, ::3], speed[::3, ::3], cmap="viridis", scale=4)
        ax.plot([-1, 1], [0, 0], "r--", lw=2, label="desired trajectory")
        any_rec = next(iter(records.values()))
        ax.plot(any_rec["eta"][:, 0], any_rec["eta"][:, 1], "b-", lw=0.8, alpha=0.6, label="vehicle (rise_ll)")
        from ll_description.core.vehicle import load_vehicle

        hull = load_vehicle()  # heading north: the hull lies along y
        ax.add_patch(
            plt.Rectangle(
                (-hull.radius, -0.5 * hull.length),
                hull.diameter,
                hull.length,
                fill=False,
                ec="k",
                lw=1.2,
                label="hull at x = 0",
            )
        )
        ax.set_xlabel("X (m)")
        ax.set_ylabel("Y (m)")
        ax.set_aspect("equal")
        ax.set_title(f"Fig. 4: background flow ({type(flow).__name__}) at t = 0")
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        paths.append(out_dir / "fig4_flow.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    # Fig. 5: true and measured sway force, error, relative error.
    rec = records.get("rise_ll") or next(iter(records.values()))
    t, F, Fh = rec["t"], rec["true_wrench"][:, 1], rec["ll_wrench"][:, 1]
    err = F - Fh
    peak = np.abs(F).max()
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axs[0].plot(t, F, "b-", label="$F_y$ (true)")
    axs[0].plot(t, Fh, "r--", label=r"$\hat F_y$ (lateral line)")
    axs[0].set_ylabel("force (N)")
    axs[0].legend(fontsize=8)
    axs[1].plot(t, err, "k-", lw=0.7)
    axs[1].set_ylabel(r"$\tilde F_y$ (N)")
    rel = np.where(np.abs(F) > 0.1 * peak, np.abs(err) / np.maximum(np.abs(F), 1e-12), np.nan)
    axs[2].plot(t, 100 * np.abs(err) / peak, "k-", lw=0.7, label=r"$|\tilde F_y|$ / max$|F_y|$")
    axs[2].plot(t, 100 * rel, "g-", lw=0.5, alpha=0.7, label=r"$|\tilde F_y| / |F_y|$ where $|F_y|$ > 10% of peak")
    axs[2].set_ylabel("relative error (%)")
    axs[2].set_xlabel("t (s)")
    axs[2].legend(fontsize=8)
    fig.suptitle("Fig. 5: hydrodynamic sway force and the lateral line's measurement")
    fig.tight_layout()
    paths.append(out_dir / "fig5_lateral_line.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    # Fig. 6: x trajectory, sway velocity, commanded force per controller.
    names = [n for n in CONTROLLERS if n in records] + [n for n in records if n not in CONTROLLERS]
    fig, axs = plt.subplots(3, len(names), figsize=(4.2 * len(names), 7.5), sharex=True, squeeze=False)
    for j, name in enumerate(names):
        r = records[name]
        axs[0, j].plot(r["t"], r["eta"][:, 0], "b-", label="actual")
        axs[0, j].plot(r["t"], r["eta_d"][:, 0], "r--", label="desired")
        axs[0, j].set_title(CONTROLLERS[name].title if name in CONTROLLERS else name, fontsize=10)
        axs[1, j].plot(r["t"], r["nu"][:, 1], "b-")
        axs[1, j].plot(r["t"], r["nu_d"][:, 1], "r--")
        axs[2, j].plot(r["t"], r["tau_request"][:, 1], "b-", lw=0.8, label="requested")
        axs[2, j].plot(r["t"], r["tau_applied"][:, 1], "k-", lw=0.5, alpha=0.6, label="after allocation")
        axs[2, j].set_xlabel("t (s)")
    axs[0, 0].set_ylabel("X (m)")
    axs[1, 0].set_ylabel("sway velocity v (m/s)")
    axs[2, 0].set_ylabel("sway force $Y_c$ (N)")
    axs[0, 0].legend(fontsize=8)
    axs[2, 0].legend(fontsize=8)
    fig.suptitle("Fig. 6: trajectory, sway velocity and commanded sway force")
    fig.tight_layout()
    paths.append(out_dir / "fig6_controllers.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths
