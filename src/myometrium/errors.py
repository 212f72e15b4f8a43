"""Error types of the package.

Every user-facing failure is a subclass of :class:`MyometriumError` (itself a ``ValueError``) and
says the rule, the value received and, where there is one, the fix. The CLI turns any of them into
one line on stderr and exit status 2, and writes no partial result.
"""

from __future__ import annotations


class MyometriumError(ValueError):
    """Base class of all errors raised on bad input or failed runs."""


class ParameterError(MyometriumError):
    """A parameter is outside its allowed range or of the wrong kind.

    Parameters
    ----------
    name : str
        The parameter's name as the user spells it (``"n_c"``, ``"dt"``, ...).
    rule : str
        The allowed range or rule, e.g. ``"in [0, 1]"``.
    value : object
        The value received.
    hint : str, optional
        How to fix it.
    """

    def __init__(self, name: str, rule: str, value: object, hint: str = "") -> None:
        self.name = name
        self.rule = rule
        self.value = value
        self.hint = hint
        msg = f"{name} must be {rule}; got {value!r}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.name, self.rule, self.value, self.hint))


class ConfigError(MyometriumError):
    """A configuration file is malformed or names an unknown key."""


class UnsupportedModelError(MyometriumError):
    """An analytic method does not cover the model as written in ``model/equations.py`` (for
    example a control law whose rest value is not linear in V)."""


class UnstableTimeStepError(ParameterError):
    """The time step lies outside the RK4 stability region for the given tissue."""


class SimulationDiverged(MyometriumError):
    """A member produced NaN/Inf or a runaway voltage during a run."""

    def __init__(self, member: int, step: int, site: tuple[int, int], value: float, vmax: float):
        self.member, self.step, self.site, self.value, self.vmax = member, step, site, value, vmax
        super().__init__(
            f"simulation diverged: member {member}, step {step}, site (y={site[0]}, x={site[1]}): "
            f"V={value!r} (|V| must stay below {vmax} and finite); reduce dt or check parameters"
        )

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.member, self.step, self.site, self.value, self.vmax))
