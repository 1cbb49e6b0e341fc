"""Drift protection for the update laws: a smooth parameter projection onto a box.

Pure gradient adaptation has no protection against drift: a disturbance, unmodelled friction or
measurement noise that correlates with the regressor moves the estimates without bound (issue 10
saw ABTTC's kinematic estimates pushed from 114 to 412 mm of error by 1 N m of Coulomb friction).
Both update laws therefore integrate

    theta_hat' = Proj(theta_hat, r),       r = the paper's unprojected rate (eq. 17, eq. 30, AJAC's)

with the Lipschitz-continuous projection of Cai, de Queiroz and Dawson (2006) / Ioannou and Sun
(Robust Adaptive Control, 1996, sec. 4.11 and 8.5.4) onto a box [lower, upper] with a boundary
layer of width `layer` inside it. Per coordinate i (a box is separable):

    c_up = clip((theta_i - (upper_i - layer_i)) / layer_i, 0, 1)     0 inside, 1 at the bound
    c_lo = clip(((lower_i + layer_i) - theta_i) / layer_i, 0, 1)
    Proj_i = r_i (1 - c_up)   if r_i > 0        (only the outward component is scaled down)
           = r_i (1 - c_lo)   if r_i < 0

Properties (the derivation; tests check each):
1. Invariance. At theta_i = upper_i, c_up = 1 and no positive rate is left, so an estimate that
   starts in the box never leaves it (continuous time). Inside the inner box
   [lower + layer, upper - layer] Proj = r: the paper's law is untouched there.
2. Lipschitz continuity in (theta, r) (c is piecewise linear in theta, and r_i (1 - c) max(r_i, 0)
   is continuous in r_i), so RK4 and the sampled-data Euler step stay accurate: no switching.
3. Lyapunov. Every Lyapunov function here holds the estimates through
   1/2 th~^T Gamma^-1 th~ (th~ = theta - theta_hat, theta the truth, constant), whose rate is
   -th~^T Gamma^-1 theta_hat'. Writing Proj(r) = r - D, the projected law's V' equals the
   unprojected law's V' plus th~^T Gamma^-1 D. With D_i = c_up r_i > 0 only when theta_hat_i >
   upper_i - layer_i >= theta_i (truth in the inner box), th~_i < 0 there, so th~_i D_i /
   Gamma_i <= 0; likewise at the lower face. Hence, for any diagonal positive Gamma and a truth
   inside the inner box, V'(projected) <= V'(unprojected): ABTTC's V2' <= -alpha|z1|^2 -
   beta|s|^2 - eta|z2|^2 - beta|Y_k th_k~|^2 and AJAC's V' <= -s^T K s - dx'^T K_v dx' - alpha
   dx^T K_p dx still hold, and every earlier Theorem (1, 2) with them. Projecting in the
   Gamma^-1 metric is what makes the cross term sign-definite; for a diagonal Gamma and a box,
   whose faces have coordinate normals n = e_i, the Gamma-metric projection
   r - c Gamma n n^T r / (n^T Gamma n) is exactly the per-coordinate scaling above.
   The paper's leakage terms (mu, nu) are part of r and pass through unchanged.
4. Discrete time. A sampled controller's Euler step theta + T Proj(theta, r) can overshoot the
   bound only if one step's outward move T |r_i| exceeds layer_i (the overshoot is then at most
   T |r_i| - layer_i, and beyond the bound the outward rate stays 0, so it goes no further).
   `BoxBounds.contains` and the tests check that runs stay inside.

Why a box on base parameters. A physically consistent set (the pseudo-inertia LMIs of Wensing,
Kim and Slotine 2018, "Linear matrix inequalities for physically consistent inertial parameter
identification"; the log-det Bregman divergence of Lee, Wensing and Park 2018/2020 for physically
consistent adaptation) is stated on the FULL per-link parameters. The controllers here adapt the
BASE parameters (regrouped combinations, from a pivoted QR, that alone are identifiable), and a
base parameter mixes several links, so those sets have no simple image in base coordinates; a
box does, is cheap per step (a few vector operations, no eigen-decomposition), and its bounds are
built from a box on the full parameters by interval arithmetic, so physically meaningful per-link
statements (a mass within a fraction of nominal plus a payload allowance, friction >= 0) enter.

numpy only (controllers know no Pinocchio). Units: those of the parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptive_tracking.exceptions import ParameterError

DEFAULT_LAYER_FRACTION = 0.1  # boundary layer: this fraction of each half-width


@dataclass(frozen=True)
class BoxBounds:
    """A box lower <= theta <= upper (per parameter) with a boundary layer `layer` (> 0) inside
    it; the projection acts only within the layer. `names` (optional) label the parameters in
    messages. Build with `BoxBounds.around(center, radius)` or directly."""

    lower: np.ndarray
    upper: np.ndarray
    layer: np.ndarray
    names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        lower = np.array(self.lower, dtype=float).ravel()
        upper = np.array(self.upper, dtype=float).ravel()
        layer = np.array(self.layer, dtype=float).ravel()
        if layer.size == 1:
            layer = np.full(lower.size, float(layer[0]))
        if not (lower.size == upper.size == layer.size):
            raise ParameterError(f"bounds have {lower.size} lower, {upper.size} upper and "
                                 f"{layer.size} layer entries")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ParameterError("parameter bounds must be finite")
        if np.any(~(layer > 0)) or np.any(2 * layer > upper - lower + 1e-300):
            raise ParameterError("every boundary layer must be > 0 and at most half its box")
        if self.names is not None and len(self.names) != lower.size:
            raise ParameterError(f"bounds have {lower.size} entries but {len(self.names)} names")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "layer", layer)
        object.__setattr__(self, "names", None if self.names is None else tuple(self.names))
        # per-step constants: the inner box and 1 / layer
        object.__setattr__(self, "_inner_upper", upper - layer)
        object.__setattr__(self, "_inner_lower", lower + layer)
        object.__setattr__(self, "_inverse_layer", 1.0 / layer)

    @classmethod
    def around(cls, center, radius, layer_fraction: float = DEFAULT_LAYER_FRACTION,
               names=None) -> BoxBounds:
        """center +- radius (radius > 0 per entry), the layer `layer_fraction` of the radius."""
        center = np.array(center, dtype=float).ravel()
        radius = np.array(radius, dtype=float).ravel()
        if radius.size == 1:
            radius = np.full(center.size, float(radius[0]))
        if not (0 < layer_fraction <= 1):
            raise ParameterError(f"layer fraction {layer_fraction!r} must be in (0, 1]")
        if radius.size != center.size or np.any(~(radius > 0)):
            raise ParameterError("box radii must be positive, one per parameter")
        return cls(center - radius, center + radius, layer_fraction * radius, names)

    @property
    def size(self) -> int:
        return int(self.lower.size)

    def project(self, theta: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Proj(theta, rate) of the module docstring (a fresh array)."""
        # 1 - c_up where the rate points up, 1 - c_lo where it points down, computed from the
        # bound itself so that it is exactly 0 there (no rounding leaves an outward rate).
        # The distance to the bound the rate points at: upper - theta for rate > 0, theta -
        # lower otherwise; then the factor min(max(distance / layer, 0), 1). Plain ufuncs with
        # `out` (np.clip and np.where cost several times more per call on short vectors).
        keep = self.upper - theta
        np.subtract(theta, self.lower, out=keep, where=rate <= 0.0)
        keep *= self._inverse_layer
        np.maximum(keep, 0.0, out=keep)
        np.minimum(keep, 1.0, out=keep)
        keep *= rate
        return keep

    def project_with(self, theta, rate, where_nonpositive=None, maximum=np.maximum,
                     minimum=np.minimum):
        """Proj(theta, rate) with the elementwise operations given; the defaults
        (np.where(rate <= 0, a, b), np.maximum, np.minimum) give exactly `project`, bit for bit
        (a test holds the two together). The form the compiled backend evaluates on symbolic
        arrays, where `project`'s in-place ufuncs cannot run."""
        if where_nonpositive is None:
            def where_nonpositive(r, a, b):
                return np.where(r <= 0.0, a, b)
        distance = where_nonpositive(rate, theta - self.lower, self.upper - theta)
        return minimum(maximum(distance * self._inverse_layer, 0.0), 1.0) * rate

    def contains(self, theta, inner: bool = False, tolerance: float = 0.0) -> bool:
        """Is theta in the box (or, inner=True, in the inner box), up to `tolerance`?"""
        theta = np.asarray(theta, dtype=float)
        lower, upper = (self._inner_lower, self._inner_upper) if inner else (self.lower, self.upper)
        return bool(np.all(theta >= lower - tolerance) and np.all(theta <= upper + tolerance))

    def outside(self, theta, inner: bool = False) -> list[str]:
        """Names (or indices) of the entries of theta outside the (inner) box."""
        theta = np.asarray(theta, dtype=float)
        lower, upper = (self._inner_lower, self._inner_upper) if inner else (self.lower, self.upper)
        bad = np.flatnonzero((theta < lower) | (theta > upper))
        return [self.names[i] if self.names else str(i) for i in bad]

    def check(self, what: str, theta, inner: bool = False) -> None:
        """ParameterError naming the entries of `what` outside the (inner) box."""
        bad = self.outside(theta, inner)
        if bad:
            where = "inner box (bounds minus layer)" if inner else "bounds"
            shown = ", ".join(bad[:5]) + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
            raise ParameterError(f"{what} is outside its projection {where} at {shown}")

    def describe(self) -> dict:
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist(),
                "layer": self.layer.tolist(), "names": None if self.names is None else list(self.names)}


def interval_image(matrix, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box of {matrix @ x : lower <= x <= upper} (interval arithmetic): the box of
    base parameters E theta_full implied by a box on the full parameters."""
    matrix = np.asarray(matrix, dtype=float)
    center = 0.5 * (np.asarray(lower, float) + np.asarray(upper, float))
    radius = 0.5 * (np.asarray(upper, float) - np.asarray(lower, float))
    middle = matrix @ center
    spread = np.abs(matrix) @ radius
    return middle - spread, middle + spread


__all__ = ["BoxBounds", "DEFAULT_LAYER_FRACTION", "interval_image"]
