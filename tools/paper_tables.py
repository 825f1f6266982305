"""`auv-paper`: the paper's comparisons, reproduced beside the paper's own numbers.

Tables 5 and 6 are exact checks of the fuzzy surface (a = 0.2). Tables 8 and 9 are response
criteria of the line case (definitions in tools.metrics); the paper gives no gains, so its
numbers are magnitudes and its orderings are claims: each ordering is checked and reported.
Last, the single- and double-input controllers are compared (response and cost per call).
`--convergence` prints instead how the Tables 8-9 drops converge as the control period shrinks
(the table of docs/sensitivity.md, "Fidelity to the continuous law"; a few minutes).
"""

from __future__ import annotations

import timeit
from dataclasses import astuple

import numpy as np

from autopilot.control import DOUBLE_INPUT
from autopilot.fuzzy import double_input_output, fuzzy_surface, signed_distance, surface_output
from autopilot.kernel.runtime import CommandParser
from autopilot.params import Gains
from tools.cases import line_case
from tools.criteria import batch_line_criteria
from tools.metrics import LineCriteria, line_criteria
from tools.simulate import batch_gains, simulate

SIGMAS = (-0.15, 0.0, 0.15)
TABLE5 = {0.5: (0.0546, 0.0845, 0.2364)}
TABLE6 = {1.0: (0.0532, 0.0807, 0.2045), 1.5: (0.0537, 0.0821, 0.2154)}
CRITERIA = ("Off-track error drop [m]", "Elevation angle error drop [deg]",
            "Elevation angle recovery time [s]", "Azimuth angle error drop [deg]",
            "Azimuth angle recovery time [s]")
TABLE8 = {-0.15: (0.3283, 0.9673, 12.2, 2.903, 14.2), 0.0: (0.2318, 0.741, 11.4, 2.318, 12.2),
          0.15: (0.1184, 0.512, 9.5, 1.433, 10.7)}
TABLE9 = {1.5: (0.5035, 2.708, 18.0, 2.764, 16.2), 1.0: (0.2566, 1.152, 12.0, 2.192, 13.1),
          0.5: (0.1184, 0.512, 8.5, 1.422, 10.4)}


#: The settings of Table 8 (sigma at lambda = 0.5) and Table 9 (lambda at sigma = 0.15), as
#: (sigma, lambda); (0.15, 0.5) is in both.
PAPER_SETTINGS = ((-0.15, 0.5), (0.0, 0.5), (0.15, 0.5), (0.15, 1.0), (0.15, 1.5))
#: A control period at which the discrete law has converged to the continuous one: halving it
#: again changes no drop of PAPER_SETTINGS by more than 0.05 % (docs/sensitivity.md).
CONTINUOUS_PERIOD = 0.00125
#: The drops of LineCriteria, with their units.
DROPS = {"off_track_drop": "m", "elevation_drop": "deg", "azimuth_drop": "deg"}


def settings_criteria(control_period: float | None = None, duration: float | None = None) -> list[LineCriteria]:
    """Line-case criteria (tools.metrics) at each of PAPER_SETTINGS, flown together as one
    batch at `control_period` [s] (None: the default) with the plant's RK4 step at
    min(0.01 s, period). A `duration` shorter than the case's still gives every drop if it
    covers the peaks (all within 4.3 s of the disturbance's end), not the recovery times."""
    sigma, lam = (np.array(v) for v in zip(*PAPER_SETTINGS))
    gains = batch_gains(len(PAPER_SETTINGS), sigma=sigma, lam=lam)
    period = {} if control_period is None else {"control_period": control_period,
                                                "plant_step": min(0.01, control_period)}
    run = simulate(line_case(), gains, duration=duration, vehicles=len(PAPER_SETTINGS), **period)
    return batch_line_criteria(run)


def convergence_table(periods: tuple[float, ...] = (0.04, 0.02, 0.01, 0.005, 0.0025)) -> list[str]:
    """Markdown: each drop of PAPER_SETTINGS at each control period, as its difference from
    the continuous law's (the drop at CONTINUOUS_PERIOD), and the largest recovery-time
    difference [s]."""
    limit = settings_criteria(CONTINUOUS_PERIOD)
    names = [f"sigma {s:g}, lambda {x:g}" for s, x in PAPER_SETTINGS]
    lines = ["Drops (off-track / elevation / azimuth) against the continuous law's, by control period",
             "",
             "| control period [s] | " + " | ".join(names) + " | largest recovery-time difference [s] |",
             "| ---: |" + " ---: |" * (len(names) + 1)]
    for period in periods:
        ours = settings_criteria(period)
        cells = []
        for o, c in zip(ours, limit):
            cells.append(" / ".join(f"{100 * (getattr(o, k) / getattr(c, k) - 1):+.1f} %" for k in DROPS))
        recovery = max(abs(getattr(o, k) - getattr(c, k)) for o, c in zip(ours, limit)
                       for k in ("elevation_recovery", "azimuth_recovery"))
        lines.append(f"| {period:g} | " + " | ".join(cells) + f" | {recovery:.2f} |")
    lines.append(f"| {CONTINUOUS_PERIOD:g} (the limit) | "
                 + " | ".join(" / ".join(f"{getattr(c, k):.4f}" for k in DROPS) for c in limit)
                 + " | - |")
    return lines


def fuzzy_table(lam: float, paper: tuple[float, ...]) -> list[str]:
    lines = [f"lambda = {lam:g}: f(d) for sigma = -0.15 / 0 / +0.15 (paper in brackets)"]
    for d in (-0.05, 0.0, 0.05):
        ours = [surface_output(fuzzy_surface(s, lam, 0.2), d) for s in SIGMAS]
        sign = -1.0 if d < 0 else (0.0 if d == 0 else 1.0)
        cells = "  ".join(f"{o:+.4f} [{sign * p:+.4f}]" for o, p in zip(ours, paper))
        lines.append(f"  d = {d:+.2f}: {cells}")
    return lines


def ordering_verdict(best_first: list[float]) -> str:
    """'holds' if the values grow strictly from the setting the paper calls best to the worst,
    'holds weakly (tie)' if they only never decrease, else 'does NOT hold'."""
    pairs = list(zip(best_first, best_first[1:]))
    if all(a < b for a, b in pairs):
        return "holds"
    if all(a <= b for a, b in pairs):
        return "holds weakly (tie)"
    return "does NOT hold"


def criteria_table(title: str, label: str, settings: dict[float, LineCriteria],
                   paper: dict[float, tuple[float, ...]], better_first: list[float]) -> list[str]:
    """Rows of a criteria table, plus which of the paper's orderings hold here.

    `better_first` lists the settings from the one the paper says is best to the worst."""
    keys = list(paper)
    head = "".join(f"{f'{label} = {k:g}':<17}ours / paper      " for k in keys)
    lines = [title, "  " + " " * 36 + head]
    for row, name in enumerate(CRITERIA):
        cells = "".join(f"{astuple(settings[k])[row]:16.4f} / {paper[k][row]:<16.4g}"
                        for k in keys)
        ours = [astuple(settings[k])[row] for k in better_first]
        lines.append(f"  {name:<36}{cells}ordering {ordering_verdict(ours)}")
    return lines


def controller_comparison(lam: float = 0.5) -> list[str]:
    """The double-input controller (Fig. 3) against the single-input one at the paper's
    lambda: at sigma = 0 (its signed-distance reduction) and at the paper's sigma = 0.15."""
    runs = {"single s=0": line_criteria(simulate(line_case(), Gains(sigma=0.0, lam=lam))),
            "single s=0.15": line_criteria(simulate(line_case(), Gains(sigma=0.15, lam=lam))),
            "double": line_criteria(simulate(line_case(), Gains(lam=lam), controller=DOUBLE_INPUT))}
    surface = fuzzy_surface(0.0, lam, 0.2)
    n = 20000
    t_single = timeit.timeit(lambda: surface_output(surface, signed_distance(0.03, -0.02, lam)),
                             number=n) / n
    t_double = timeit.timeit(lambda: double_input_output(0.03, -0.02, 0.2, lam), number=n) / n
    lines = [f"Single-input (7 rules) vs double-input (49 rules) at lambda = {lam:g}, line case",
             "  " + " " * 36 + "".join(f"{name:>15}" for name in runs)]
    for row, name in enumerate(CRITERIA):
        lines.append(f"  {name:<36}" + "".join(f"{astuple(c)[row]:15.4f}" for c in runs.values()))
    lines.append(f"  cost per call: single {t_single * 1e6:.2f} us, double {t_double * 1e6:.2f} us "
                 f"({t_double / t_single:.1f}x)")
    return lines


def parser() -> CommandParser:
    p = CommandParser(prog="auv-paper", description=__doc__)
    p.add_argument("--convergence", action="store_true",
                   help="print the convergence of the drops with the control period instead")
    return p


def main(argv: list[str] | None = None) -> int:
    if parser().parse_args(argv).convergence:
        print("\n".join(convergence_table()))
        return 0
    out = ["Table 5 (a = 0.2)"] + fuzzy_table(0.5, TABLE5[0.5])
    out += ["Table 6 (a = 0.2)"] + fuzzy_table(1.0, TABLE6[1.0]) + fuzzy_table(1.5, TABLE6[1.5])
    sig = {s: line_criteria(simulate(line_case(), Gains(sigma=s))) for s in SIGMAS}
    out += criteria_table("Table 8: line case, lambda = 0.5", "sigma", sig, TABLE8,
                          [0.15, 0.0, -0.15])
    lam = {x: line_criteria(simulate(line_case(), Gains(lam=x))) for x in (1.5, 1.0, 0.5)}
    out += criteria_table("Table 9: line case, sigma = 0.15", "lambda", lam, TABLE9,
                          [0.5, 1.0, 1.5])
    out += controller_comparison()
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
