"""PNG figures of a recorded run, in the spirit of the paper's Figs. 6-12."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tools.simulate import Run  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_path(run: Run, path: Path) -> Path:
    """Fig. 6 / 10: the 3D path (desired and flown), the vehicle and the virtual target at the
    end; depth is drawn downwards."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(run["x_p"], run["y_p"], run["z_p"], "r-", lw=1.2, label="desired path (virtual target)")
    ax.plot(run["x"], run["y"], run["z"], "b--", lw=1.0, label="AUV")
    ax.scatter([run["x"][-1]], [run["y"][-1]], [run["z"][-1]], c="b", marker="*", s=80,
               label="AUV (end)")
    ax.scatter([run["x_p"][-1]], [run["y_p"][-1]], [run["z_p"][-1]], facecolors="none",
               edgecolors="r", s=60, label="virtual target (end)")
    ax.scatter([run["x"][0]], [run["y"][0]], [run["z"][0]], c="k", marker="o", s=20, label="start")
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("z depth [m]")
    ax.invert_zaxis()
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{run.case}: 3D path following")
    return _save(fig, path)


def plot_errors(run: Run, path: Path) -> Path:
    """Fig. 7 / 11: position errors and angle errors."""
    t = run["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for name in ("x_e", "y_e", "z_e", "off_track"):
        axes[0].plot(t, run[name], label=name)
    axes[0].set_ylabel("position error [m]")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, np.degrees(run["elevation_error"]), label="elevation error ups_P - ups")
    axes[1].plot(t, np.degrees(run["azimuth_error"]), label="azimuth error chi_P - chi")
    axes[1].set_ylabel("angle error [deg]")
    axes[1].legend(fontsize=8)
    axes[2].plot(t, np.degrees(run["chi"]), label="azimuth chi")
    axes[2].plot(t, np.degrees(run["chi_d"]), "--", label="chi_d")
    axes[2].plot(t, np.degrees(run["ups"]) * 10, label="elevation ups x10")
    axes[2].plot(t, np.degrees(run["ups_d"]) * 10, "--", label="ups_d x10")
    axes[2].set_ylabel("angle [deg]")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(fontsize=8)
    fig.suptitle(f"{run.case}: path-following errors")
    return _save(fig, path)


def plot_speeds(run: Run, path: Path) -> Path:
    """Fig. 12: linear and angular speeds, resultant speed, sideslip and attack angles."""
    t = run["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for name in ("u", "v", "w"):
        axes[0].plot(t, run[name], label=name)
    axes[0].plot(t, run["speed"], label="U")
    axes[0].plot(t, run["speed_d"], "k--", label="U_d")
    axes[0].set_ylabel("speed [m/s]")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, run["q"], label="q")
    axes[1].plot(t, run["r"], label="r")
    axes[1].set_ylabel("rate [rad/s]")
    axes[1].legend(fontsize=8)
    axes[2].plot(t, np.degrees(run["beta"]), label="sideslip beta")
    axes[2].plot(t, np.degrees(run["alpha"]), label="attack alpha")
    axes[2].set_ylabel("angle [deg]")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(fontsize=8)
    fig.suptitle(f"{run.case}: speeds and angles")
    return _save(fig, path)


def plot_controls(run: Run, path: Path) -> Path:
    """Fig. 8: surge force and pitch and yaw moments."""
    t = run["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, name, unit in zip(axes, ("tau_u", "tau_q", "tau_r"), ("N", "N m", "N m")):
        ax.plot(t, run[name])
        ax.set_ylabel(f"{name} [{unit}]")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{run.case}: control inputs")
    return _save(fig, path)


def write_figures(run: Run, folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    return [
        plot_path(run, folder / f"{run.case}_path.png"),
        plot_errors(run, folder / f"{run.case}_errors.png"),
        plot_speeds(run, folder / f"{run.case}_speeds.png"),
        plot_controls(run, folder / f"{run.case}_controls.png"),
    ]
