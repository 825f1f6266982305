"""Single-input (eqs 24-32, Tables 1-4) and double-input (Fig. 3) fuzzy controllers.

Consequents are first-order TSK lines l_i = a d + b_i (eq 27) with b_i = -1, -2/3, ..., 1:
the spacing is 1/3, not the "b = 1/2" printed under Table 4 (docs/paper-notes.md). The single-input
surface is evaluated two ways that must agree: the literal weighted average of eq (28), and
the closed-form piecewise-linear f(d) = kappa_k d + gamma_k of eq (32), whose kappa_k and
gamma_k are derived from the breakpoints (Table 3) rather than copied from Table 4, which has
misprints in gamma_2 and gamma_5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.kernel.compiled import compiled, compiled_inline
from autopilot.params import sigma_limit

RULE_INTERCEPTS: tuple[float, ...] = (-1.0, -2.0 / 3.0, -1.0 / 3.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0)


@compiled
def signed_distance(e_bar: float, e_bar_dot: float, lam: float) -> float:
    """Eq (25): d = (e_bar + lambda e_bar_dot) / sqrt(1 + lambda^2), the signed distance of the
    scaled phase-plane point (e_bar, e_bar_dot) to the switching line L_ZE of eq (24)."""
    return (e_bar + lam * e_bar_dot) / math.sqrt(1.0 + lam * lam)


def breakpoints(sigma: float, lam: float) -> tuple[float, ...]:
    """Table 2 (as corrected in docs/paper-notes.md): x1..x7 of the input membership functions.

    c = (1 + lambda) / sqrt(1 + lambda^2); x = (-c/2, -c/3 + sigma, -c/6 + sigma, 0,
    c/6 - sigma, c/3 - sigma, c/2); sigma must lie in (-c/6, c/6).
    """
    limit = sigma_limit(lam)
    inside = np.abs(sigma) < limit  # floats, or arrays of a batch
    if not np.all(inside):
        first = int(np.argmin(np.broadcast_to(inside, np.shape(inside)).ravel()))
        bad = [float(np.ravel(np.broadcast_to(v, np.shape(inside)))[first]) for v in (sigma, limit, lam)]
        where = f" (vehicle {first} of the batch)" if np.ndim(inside) else ""
        raise ValueError(f"sigma {bad[0]:g} outside (-{bad[1]:.4f}, {bad[1]:.4f}) for lambda {bad[2]:g}{where}")
    c = 6.0 * limit
    return (-c / 2, -c / 3 + sigma, -c / 6 + sigma, 0.0, c / 6 - sigma, c / 3 - sigma, c / 2)


@dataclass(frozen=True)
class FuzzySurface:
    """The piecewise-linear single-input surface of eq (32), one line per interval.

    kappa[k], gamma[k] hold on interval k: (-inf, x1] is 0, (x_k, x_k+1) is k, [x7, inf) is 7.
    """

    sigma: float
    lam: float
    a: float
    x: tuple[float, ...]
    kappa: tuple[float, ...]
    gamma: tuple[float, ...]


def fuzzy_surface(sigma: float, lam: float, a: float = 0.2) -> FuzzySurface:
    """Table 3: kappa_k = (b_k+1 - b_k) / (x_k+1 - x_k) + a, gamma_k = (x_k+1 b_k - x_k b_k+1)
    / (x_k+1 - x_k) inside (x1, x7); kappa = a, gamma = b_1 or b_7 outside."""
    x = breakpoints(sigma, lam)
    b = RULE_INTERCEPTS
    kappa = [a]
    gamma = [b[0]]
    for k in range(6):
        width = x[k + 1] - x[k]
        kappa.append((b[k + 1] - b[k]) / width + a)
        gamma.append((x[k + 1] * b[k] - x[k] * b[k + 1]) / width)
    kappa.append(a)
    gamma.append(b[6])
    return FuzzySurface(sigma, lam, a, x, tuple(kappa), tuple(gamma))


#: A surface as a row of floats (`surface_row`): its 7 breakpoints x, the 8 slopes kappa, the 8 intercepts gamma.
SURFACE_SIZE = 23


def surface_row(surface: FuzzySurface) -> tuple[float, ...]:
    """`surface` as the SURFACE_SIZE floats `surface_value` reads: x, kappa, gamma."""
    return (*surface.x, *surface.kappa, *surface.gamma)


@compiled_inline
def surface_value(table: np.ndarray, row: int, start: int, d: float) -> float:
    """Eq (32): f(d) = kappa_k d + gamma_k on the interval k that contains d, k = the number of
    breakpoints x below d, for the surface stored as `surface_row` from column `start` of row
    `row` of `table` (one row per vehicle)."""
    k = 0
    for i in range(7):
        if table[row, start + i] < d:
            k += 1
    return table[row, start + 7 + k] * d + table[row, start + 15 + k]


def surface_output(surface: FuzzySurface, d: float) -> float:
    """Eq (32) of `surface` at d (`surface_value`)."""
    return surface_value(np.array([surface_row(surface)]), 0, 0, float(d))


def memberships(x: tuple[float, ...], d: float) -> tuple[float, ...]:
    """Table 2 / Fig. 4: degrees mu_1..mu_7 of d in trapmf[-inf,-inf,x1,x2], trimf[x_i-1,x_i,x_i+1]
    for i = 2..6, and trapmf[x6,x7,inf,inf]."""
    mu = []
    for i in range(7):
        left = x[i - 1] if i > 0 else -math.inf
        right = x[i + 1] if i < 6 else math.inf
        if d <= x[i]:
            mu.append(1.0 if i == 0 else max(0.0, (d - left) / (x[i] - left)))
        else:
            mu.append(1.0 if i == 6 else max(0.0, (right - d) / (right - x[i])))
    return tuple(mu)


def weighted_average_output(surface: FuzzySurface, d: float) -> float:
    """Eq (28): f = sum(mu_i l_i) / sum(mu_i) with l_i = a d + b_i (eq 27), the literal TSK
    defuzzification. Equals surface_output(surface, d) (eq 32) for every d."""
    mu = memberships(surface.x, d)
    return sum(m * (surface.a * d + b) for m, b in zip(mu, RULE_INTERCEPTS)) / sum(mu)


# Double-input controller (section 3.2.1, Fig. 3): 7 triangular sets per input, centred at
# -1, -2/3, ..., 1 (saturating at the ends), 49 rules whose consequent index follows the
# Toeplitz pattern clamp(i + j) and whose consequents are the same TSK lines a d + b as above,
# with d the signed distance of eq (25). Its grid lies on the plane (e', e_dot') =
# 2 / (1 + lambda) (e_bar, lambda e_bar_dot): there the lines of equal rule index, e' + e_dot' =
# k / 3, are the switching lines e_bar + lambda e_bar_dot = k (1 + lambda) / 6, at distance
# k c / 6 from L_ZE, which are the single-input breakpoints x_k of Table 2 at sigma = 0. So for
# every lambda the single-input controller with sigma = 0 is its signed-distance reduction: the
# two agree on the rule grid and along the diagonal e' = e_dot', and differ in between (product
# inference) and where the Toeplitz index is clamped. At lambda = 1 the plane is (e_bar,
# e_bar_dot) itself.


@compiled
def triangle_degree(value: float, i: int) -> float:
    """Degree of `value` in the i-th (0..6) triangular set of the double-input controller, centred
    at (i - 3) / 3, with width 1/3 on each side; the outer two saturate at 1 beyond their centre."""
    centre = (i - 3) / 3.0
    if (i == 0 and value <= centre) or (i == 6 and value >= centre):
        return 1.0
    return max(0.0, 1.0 - abs(value - centre) * 3.0)


@compiled
def double_input_output(e_bar: float, e_bar_dot: float, a: float = 0.2, lam: float = 1.0) -> float:
    """Fig. 3 double-input TSK controller with switching-line slope `lam`: 7 x 7 rules on the
    plane 2 / (1 + lambda) (e_bar, lambda e_bar_dot) (see above) with product inference and
    weighted average defuzzification; rule (i, j) outputs a d + b_clamp(i+j) with d the signed
    distance of eq (25), (e_bar + lambda e_bar_dot) / sqrt(1 + lambda^2)."""
    scale = 2.0 / (1.0 + lam)
    e_scaled = scale * e_bar
    e_dot_scaled = scale * (lam * e_bar_dot)
    d = signed_distance(e_bar, e_bar_dot, lam)
    num = 0.0
    den = 0.0
    for i in range(7):
        me = triangle_degree(e_scaled, i)
        if me == 0.0:
            continue
        for j in range(7):
            md = triangle_degree(e_dot_scaled, j)
            if md == 0.0:
                continue
            weight = me * md
            index = min(6, max(0, i + j - 3))
            num += weight * (a * d + RULE_INTERCEPTS[index])
            den += weight
    return num / den
