"""Fixed-rate dividers driven by a passed-in time (integer microseconds); never reads a clock.

The flight-controller process and the in-process runner tick the very same dividers, so a loop runs at the
same simulated instants in both.
"""

from __future__ import annotations

from typing import Any


class Divider:
    """Due once per period: at the first tick and then at every multiple of the period after it."""

    __slots__ = ("next_us", "period_us", "rate_hz")

    def __init__(self, rate_hz: int) -> None:
        if rate_hz <= 0 or 1_000_000 % rate_hz:
            raise ValueError(f"rate {rate_hz} Hz must be positive and divide 1e6 (whole microseconds)")
        self.rate_hz = rate_hz
        self.period_us = 1_000_000 // rate_hz
        self.next_us: int | None = None

    def reset(self) -> None:
        """Forget the phase: the next ``due`` call is due."""
        self.next_us = None

    def due(self, t_us: int) -> bool:
        """True if the loop should run at ``t_us``; late calls run once and re-align to the period grid."""
        nxt = self.next_us
        if nxt is not None and t_us < nxt:
            return False
        self.next_us = next_due_us(t_us, self.period_us)
        return True


class FieldDivider(Divider):
    """A :class:`Divider` whose next due time and period are fields of a record (``fc.state``: ``NAME_next``,
    ``NAME_period``), which fc's compiled exchange advances too."""

    __slots__ = ("_next",)

    def __init__(self, rate_hz: int, record: Any, name: str) -> None:
        self._next = record[f"{name}_next"]  # a view of the field
        super().__init__(rate_hz)
        record[f"{name}_period"] = self.period_us

    @property  # type: ignore[override]
    def next_us(self) -> int | None:
        v = self._next.item(0)
        return None if v < 0 else v

    @next_us.setter
    def next_us(self, value: int | None) -> None:
        self._next[0] = -1 if value is None else value


def next_due_us(t_us: int, period_us: int) -> int:
    """The period grid's next instant after ``t_us`` (the one implementation: ``Divider`` and fc's compiled
    exchange kernel, ``fc.exchange``)."""
    return (t_us // period_us + 1) * period_us
