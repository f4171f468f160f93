"""What the attacker may spend: an amplitude bound per field (|a(t)| <= a_max on every channel
of that field, the class of the paper's Assumption 3), a total energy (sum over channels of
the integral of a^2 over the window), a band limit f_max [Hz]; any combination."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

from .._errors import AttackError
from ..network._attacks import FIELDS


@dataclasses.dataclass(frozen=True)
class Budget:
    amplitude: Mapping[str, float | None]  # field -> a_max (None: no amplitude bound)
    energy: float | None = None  # [field unit^2 s], summed over the channels
    band: float | None = None  # [Hz]

    def __post_init__(self):
        if not self.amplitude:
            raise AttackError("budget: name at least one field (e.g. `v=1.0,omega=1.0`)")
        for field, a_max in self.amplitude.items():
            if field not in FIELDS:
                raise AttackError(f"budget: unknown field {field!r} (one of {', '.join(FIELDS)})")
            if a_max is not None and not (math.isfinite(a_max) and a_max > 0.0):
                raise AttackError(f"budget: {field} = {a_max!r}: a bound must be positive")
        for name, value in (("energy", self.energy), ("band", self.band)):
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise AttackError(f"budget: {name} = {value!r} must be positive")
        if self.energy is None and any(a is None for a in self.amplitude.values()):
            unbounded = [f for f, a in self.amplitude.items() if a is None]
            raise AttackError(
                f"budget: {', '.join(unbounded)} has no amplitude bound and there is no "
                "energy budget: the attack would be unbounded"
            )

    def __hash__(self) -> int:  # a static argument of compiled programs (attack/_rollout.py)
        return hash((tuple(self.amplitude.items()), self.energy, self.band))

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(self.amplitude)

    def describe(self) -> str:
        parts = [f"|a_{f}| <= {a:g}" for f, a in self.amplitude.items() if a is not None]
        if self.energy is not None:
            parts.append(f"sum int a^2 dt <= {self.energy:g}")
        if self.band is not None:
            parts.append(f"f <= {self.band:g} Hz")
        return ", ".join(parts)


def parse_budget(
    text: str | Mapping[str, float | None] | Budget,
    energy: float | None = None,
    band: float | None = None,
) -> Budget:
    """`v=1.0,omega=1.0` (or a mapping): an amplitude bound per field; a bare `v` is a field
    bounded only by the energy budget."""
    if isinstance(text, Budget):
        if energy is not None or band is not None:
            raise AttackError("budget: give energy and band inside the Budget, or as options")
        return text
    amplitude: dict[str, float | None] = {}
    if isinstance(text, Mapping):
        amplitude = {str(k): (None if v is None else float(v)) for k, v in text.items()}
        return Budget(amplitude, energy, band)
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        field, _, value = item.partition("=")
        field = field.strip()
        try:
            amplitude[field] = float(value) if value.strip() else None
        except ValueError:
            raise AttackError(f"budget: {item!r} is not `field=bound` (e.g. `v=1.0`)") from None
    return Budget(amplitude, energy, band)
