"""The load between the two walls: the fields every scene and every model of a structure share.

A chain ``Scene``, a ``PackingScene``, the packing's network ``Model`` and the
benchmarks' reference data all hold the same six numbers with the same
meaning, so they are declared once here and inherited. They are keyword-only,
so a subclass's own fields keep their places in its constructor.
"""
from __future__ import annotations

from dataclasses import KW_ONLY, dataclass, fields


@dataclass(frozen=True)
class WallLoad:
    """``strain``: compaction of the reference wall gap (dimensionless); ``t_cold``, ``t_hot``: wall
    temperatures (K); ``t_ref``: the temperature of the reference radii (K); ``h_cold``, ``h_hot``:
    wall heat-transfer coefficients (W/(m^2 K), ``inf`` for a perfect wall, 0 insulating)."""

    _: KW_ONLY
    strain: float
    t_cold: float
    t_hot: float
    t_ref: float
    h_cold: float
    h_hot: float

    @property
    def dT(self) -> float:
        """t_hot - t_cold (K)."""
        return self.t_hot - self.t_cold

    def load_fields(self, **changes: float) -> dict[str, float]:
        """The six load fields as floats, with ``changes`` (e.g. another ``t_hot`` along a continuation;
        a change given as None keeps the field's value)."""
        out = {name: float(getattr(self, name)) for name in LOAD_FIELDS}
        out.update({k: float(v) for k, v in changes.items() if v is not None})
        return out


#: The names of the load fields, in order.
LOAD_FIELDS = tuple(f.name for f in fields(WallLoad))
