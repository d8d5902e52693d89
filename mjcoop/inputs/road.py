"""Road surfaces (the paper's Figure 11 mu-slip curves) and road layouts.

Figure 11 is missing from the converted paper; mjcoop uses Burckhardt's classic family
``mu(s) = c1 (1 - exp(-c2 s)) - c3 s`` with the widely published coefficients for six
surfaces. A surface given as ``mu=X`` is the wet-asphalt curve scaled so that its peak is
X (the paper's test road is "a wet road with mu = 0.5"). The scaling keeps the wet-asphalt
shape: peak at slip 0.131, sliding value 0.64 of the peak.

A :class:`Road` is a list of patches along the world x axis (the initial heading), each
with a surface for the left half (y >= 0) and the right half (y < 0) of the road, so
mu-jumps and split-mu are both patches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from mjcoop.errors import InputError

if TYPE_CHECKING:
    import numpy as np

BURCKHARDT: dict[str, tuple[float, float, float]] = {
    "dry_asphalt": (1.2801, 23.99, 0.52),
    "wet_asphalt": (0.857, 33.822, 0.347),
    "dry_cobblestone": (1.3713, 6.4565, 0.6691),
    "wet_cobblestone": (0.4004, 33.708, 0.1204),
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.0),
}
SCALED_BASE = "wet_asphalt"
MU_MAX = 2.0


@dataclass(frozen=True)
class Surface:
    """One mu-slip curve ``mu(s) = k (c1 (1 - exp(-c2 s)) - c3 s)``, slip s in [0, 1]."""

    name: str
    c1: float
    c2: float
    c3: float
    scale: float = 1.0

    def mu(self, slip):
        """Friction coefficient at slip (scalar or array, braking slip >= 0)."""
        import numpy as np  # lazy: start-up time (a bad flag is refused before numpy loads)

        s = np.asarray(slip, dtype=float)
        out = self.scale * (self.c1 * (1.0 - np.exp(-self.c2 * s)) - self.c3 * s)
        return float(out) if out.ndim == 0 else out

    @property
    def peak_slip(self) -> float:
        """Slip of the curve's maximum (d mu / d s = 0), clipped to [0, 1]."""
        if self.c3 <= 0.0:
            return 1.0
        s = math.log(self.c1 * self.c2 / self.c3) / self.c2
        return min(max(s, 0.0), 1.0)

    @property
    def peak_mu(self) -> float:
        return self.mu(self.peak_slip)

    @property
    def slide_mu(self) -> float:
        """mu of a locked wheel (slip 1)."""
        return self.mu(1.0)

    @property
    def initial_slope(self) -> float:
        """d mu / d s at s = 0: the slip stiffness per unit load."""
        return self.scale * (self.c1 * self.c2 - self.c3)

    def coefficients(self) -> tuple[float, float, float]:
        """(c1, c2, c3) with the scale folded into c1 and c3."""
        return (self.scale * self.c1, self.c2, self.scale * self.c3)


def surface(spec: str) -> Surface:
    """Parse a surface name (``dry_asphalt``, ..., ``ice``) or ``mu=X`` with 0 < X <= 2."""
    if not isinstance(spec, str):
        raise InputError(f"road: must be a surface name or mu=X, got {spec!r}")
    key = spec.strip().lower()
    if key in BURCKHARDT:
        return Surface(key, *BURCKHARDT[key])
    if key.startswith("mu="):
        text = key[3:]
        try:
            peak = float(text)
        except ValueError:
            raise InputError(f"road: mu must be a number in (0, {MU_MAX}], got {text!r}") from None
        if not (0.0 < peak <= MU_MAX) or not math.isfinite(peak):
            raise InputError(f"road: mu must lie in (0, {MU_MAX}], got {text}")
        base = Surface(SCALED_BASE, *BURCKHARDT[SCALED_BASE])
        return Surface(f"mu={peak:g}", *BURCKHARDT[SCALED_BASE], scale=peak / base.peak_mu)
    allowed = ", ".join(BURCKHARDT)
    raise InputError(f"road: unknown surface {spec!r}; allowed: {allowed}, or mu=X with 0 < X <= {MU_MAX}")


@dataclass(frozen=True)
class Patch:
    """A stretch of road from ``start_m`` (world x) on, until the next patch starts."""

    start_m: float
    left: Surface
    right: Surface


@dataclass(frozen=True)
class Road:
    """Patches sorted by start; the first covers everything before it as well."""

    patches: tuple[Patch, ...] = field(default_factory=tuple)

    @staticmethod
    def uniform(spec: str) -> "Road":
        s = surface(spec)
        return Road((Patch(-math.inf, s, s),))

    def describe(self) -> str:
        parts = []
        for p in self.patches:
            where = "" if math.isinf(p.start_m) else f"from {p.start_m:g} m: "
            what = p.left.name if p.left == p.right else f"left {p.left.name} / right {p.right.name}"
            parts.append(where + what)
        return "; ".join(parts)

    @property
    def peak_mu(self) -> float:
        """The lowest peak mu anywhere on the road (the limit the driver must respect)."""
        return min(min(p.left.peak_mu, p.right.peak_mu) for p in self.patches)

    @property
    def peak_mu_max(self) -> float:
        """The highest peak mu anywhere on the road."""
        return max(max(p.left.peak_mu, p.right.peak_mu) for p in self.patches)

    def surface_at(self, x_m: float, y_m: float) -> Surface:
        patch = self.patches[0]
        for p in self.patches[1:]:
            if x_m >= p.start_m:
                patch = p
        return patch.left if y_m >= 0.0 else patch.right

    def as_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(starts (P,), coefficients (P, 2, 5)) for the tyre kernel: per patch and side
        (0 left, 1 right): c1, c2, c3 (scaled), initial slope, peak mu."""
        import numpy as np  # lazy: start-up time (a bad flag is refused before numpy loads)

        starts = np.array([p.start_m for p in self.patches], dtype=float)
        starts[0] = -1e300
        coef = np.zeros((len(self.patches), 2, 5))
        for i, p in enumerate(self.patches):
            for j, s in enumerate((p.left, p.right)):
                c1, c2, c3 = s.coefficients()
                coef[i, j] = (c1, c2, c3, s.initial_slope, s.peak_mu)
        return starts, coef

    def to_dicts(self) -> list[dict]:
        """The road as rerun and reports want it."""
        out = []
        for i, p in enumerate(self.patches):
            end = self.patches[i + 1].start_m if i + 1 < len(self.patches) else math.inf
            start = p.start_m
            if p.left == p.right:
                out.append(dict(start_m=start, end_m=end, side="both", surface=p.left.name,
                                peak_mu=p.left.peak_mu))
            else:
                for side, s in (("left", p.left), ("right", p.right)):
                    out.append(dict(start_m=start, end_m=end, side=side, surface=s.name,
                                    peak_mu=s.peak_mu))
        return out
