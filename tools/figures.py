"""PNG figures of a recorded run, in the spirit of the paper's Figs. 6-12."""

from __future__ import annotations

from dataclasses import dataclass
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


@dataclass(frozen=True)
class Curve:
    """One line of a panel: the run's `column` (in degrees if `degrees`, times `factor`), drawn
    with the matplotlib format `fmt`, named `label` in the legend (none: no legend entry)."""

    column: str
    label: str | None = None
    fmt: str = "-"
    degrees: bool = False
    factor: float = 1.0

    def values(self, run: Run) -> np.ndarray:
        values = np.degrees(run[self.column]) if self.degrees else run[self.column]
        return values * self.factor if self.factor != 1.0 else values


def _plot_panels(run: Run, path: Path, title: str, panels: list[tuple[str, list[Curve]]],
                 height: float = 8.0) -> Path:
    """Panels stacked over the shared time axis, each (y label, its curves), titled `title`."""
    t = run["t"]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, height), sharex=True)
    for ax, (ylabel, curves) in zip(axes, panels):
        for curve in curves:
            ax.plot(t, curve.values(run), curve.fmt, label=curve.label)
        ax.set_ylabel(ylabel)
        if any(curve.label for curve in curves):
            ax.legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{run.case}: {title}")
    return _save(fig, path)


def plot_errors(run: Run, path: Path) -> Path:
    """Fig. 7 / 11: position errors and angle errors."""
    return _plot_panels(run, path, "path-following errors", [
        ("position error [m]", [Curve(name, name) for name in ("x_e", "y_e", "z_e", "off_track")]),
        ("angle error [deg]", [Curve("elevation_error", "elevation error ups_P - ups", degrees=True),
                               Curve("azimuth_error", "azimuth error chi_P - chi", degrees=True)]),
        ("angle [deg]", [Curve("chi", "azimuth chi", degrees=True), Curve("chi_d", "chi_d", "--", degrees=True),
                         Curve("ups", "elevation ups x10", degrees=True, factor=10.0),
                         Curve("ups_d", "ups_d x10", "--", degrees=True, factor=10.0)]),
    ])


def plot_speeds(run: Run, path: Path) -> Path:
    """Fig. 12: linear and angular speeds, resultant speed, sideslip and attack angles."""
    return _plot_panels(run, path, "speeds and angles", [
        ("speed [m/s]", [*(Curve(name, name) for name in ("u", "v", "w")), Curve("speed", "U"),
                         Curve("speed_d", "U_d", "k--")]),
        ("rate [rad/s]", [Curve("q", "q"), Curve("r", "r")]),
        ("angle [deg]", [Curve("beta", "sideslip beta", degrees=True), Curve("alpha", "attack alpha", degrees=True)]),
    ])


def plot_controls(run: Run, path: Path) -> Path:
    """Fig. 8: surge force and pitch and yaw moments."""
    return _plot_panels(run, path, "control inputs", [
        (f"{name} [{unit}]", [Curve(name)]) for name, unit in (("tau_u", "N"), ("tau_q", "N m"), ("tau_r", "N m"))
    ], height=7.0)


def write_figures(run: Run, folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    return [
        plot_path(run, folder / f"{run.case}_path.png"),
        plot_errors(run, folder / f"{run.case}_errors.png"),
        plot_speeds(run, folder / f"{run.case}_speeds.png"),
        plot_controls(run, folder / f"{run.case}_controls.png"),
    ]
