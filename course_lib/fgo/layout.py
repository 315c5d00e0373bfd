"""State layout of a GNSS factor graph: what one epoch's state block holds, and named views of it
(course_lib.fgo, floor 2b). Derived in notebooks/12_factor_graphs.ipynb."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import gnss

__all__ = ["FgoError", "StateLayout", "StateViews"]


class FgoError(ValueError):
    """A factor graph that cannot be solved as posed (empty, unconnected, unobservable state)."""


@dataclass(frozen=True)
class StateLayout:
    """Layout of one epoch's state block: [p (3), v (3)?, b_1..b_ns, d?, extra...].

    n_sys: number of clock biases (one per constellation present, contract 1; 0 for a graph of
    position fixes, which has no clock); velocity / drift:
    whether v (m/s) and the clock drift d (m/s) are states; extra: names of further states appended
    after the clock (the GNSS/INS filter adds attitude and IMU biases).
    """

    n_sys: int = 1
    velocity: bool = True
    drift: bool = True
    extra: tuple = ()
    systems: tuple | None = None

    def __post_init__(self):
        if int(self.n_sys) < 0:
            raise ValueError(f"n_sys (number of clock biases) must be 0 or more, got {self.n_sys!r}")
        if self.systems is None:  # one clock per constellation, in the kit's order (GPS, BDS, ...)
            object.__setattr__(self, "systems", tuple(range(self.n_sys)))
        elif len(self.systems) != self.n_sys:
            raise ValueError(f"systems {tuple(self.systems)!r} must name one constellation per clock bias "
                             f"(n_sys = {self.n_sys}), got {len(self.systems)}")
        else:
            object.__setattr__(self, "systems", tuple(int(s) for s in self.systems))

    @property
    def system_names(self) -> tuple:
        return tuple(gnss.SYSTEM_NAMES.get(int(s), str(int(s))) for s in self.systems)

    @property
    def pos(self) -> slice:
        return slice(0, 3)

    @property
    def vel(self) -> slice:
        if not self.velocity:
            raise FgoError("this state layout has no velocity")
        return slice(3, 6)

    @property
    def bias(self) -> slice:
        o = 6 if self.velocity else 3
        return slice(o, o + self.n_sys)

    @property
    def i_drift(self) -> int:
        if not self.drift:
            raise FgoError("this state layout has no clock drift")
        return self.bias.stop

    @property
    def i_extra(self) -> int:
        return self.bias.stop + (1 if self.drift else 0)

    @property
    def nx(self) -> int:
        return self.i_extra + len(self.extra)

    @property
    def names(self) -> list:
        out = ["x", "y", "z"] + (["vx", "vy", "vz"] if self.velocity else [])
        out += [f"b_{self.system_names[s] if s < len(self.system_names) else s}" for s in range(self.n_sys)]
        out += (["d"] if self.drift else []) + list(self.extra)
        return out

    def indices(self, components) -> np.ndarray:
        """State offsets of 'pos', 'vel', 'clock' (biases + drift), 'bias', 'drift', 'all', or a list."""
        if isinstance(components, str):
            c = components.lower()
            table = {"pos": range(0, 3), "all": range(self.nx), "bias": range(self.bias.start, self.bias.stop)}
            if self.velocity:
                table["vel"] = range(3, 6)
                table["posvel"] = range(0, 6)
            if self.drift:
                table["drift"] = [self.i_drift]
            table["clock"] = list(table["bias"]) + ([self.i_drift] if self.drift else [])
            if c not in table:
                raise ValueError(f"unknown state components {components!r}; choose one of {sorted(table)}")
            return np.asarray(list(table[c]), dtype=np.int64)
        idx = np.asarray(components, dtype=np.int64).ravel()
        if idx.size == 0 or idx.min() < 0 or idx.max() >= self.nx or np.unique(idx).size != idx.size:
            raise ValueError(f"state components must be distinct offsets in [0, {self.nx}), got {components!r}")
        return idx

    @classmethod
    def for_measurements(cls, meas: gnss.GnssMeasurements, *, velocity: bool = True, drift: bool = True,
                         extra: tuple = ()) -> "StateLayout":
        systems = tuple(int(s) for s in meas.systems) or (gnss.GPS,)
        return cls(n_sys=len(systems), velocity=velocity, drift=drift, extra=tuple(extra), systems=systems)


class StateViews:
    """Named views of the state matrix x (N, nx) of a result (contract order); needs x and layout."""

    @property
    def pos_ecef_m(self) -> np.ndarray:
        return self.x[:, 0:3]

    @property
    def vel_ecef_mps(self) -> np.ndarray:
        return self.x[:, self.layout.vel] if self.layout.velocity else np.full((self.x.shape[0], 3), np.nan)

    @property
    def clock_bias_m(self) -> np.ndarray:
        return self.x[:, self.layout.bias]

    @property
    def clock_drift_mps(self) -> np.ndarray:
        return self.x[:, self.layout.i_drift] if self.layout.drift else np.full(self.x.shape[0], np.nan)
