"""The row every claim function returns, and the three verdicts."""

from __future__ import annotations

HOLDS, FAILS, NA = "holds", "does not hold", "not measurable at this scale"

__all__ = ["FAILS", "HOLDS", "NA", "row"]


def row(claim: str, measured: str, verdict: str | bool | None) -> dict[str, str]:
    """A report row. ``verdict`` is the verdict text, or None (not measurable at this scale), or a
    truth value (NumPy's included): true holds, false does not hold."""
    if verdict is None:
        verdict = NA
    elif not isinstance(verdict, str):
        verdict = HOLDS if verdict else FAILS
    return {"claim": claim, "measured": measured, "verdict": verdict}
