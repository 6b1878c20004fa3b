"""Cell formatting shared by the markdown tables partflow writes (results, reports, BENCHMARKS.md)."""

from __future__ import annotations


def number(value: float | None, digits: int = 1) -> str:
    """``value`` with ``digits`` decimals, or "-" when there is none."""
    return "-" if value is None else f"{value:.{digits}f}"


def percent(fraction: float | None) -> str:
    """A fraction in [0, 1] as a whole percentage ("25%"), or "-" when there is none."""
    return "-" if fraction is None else f"{100 * fraction:.0f}%"
