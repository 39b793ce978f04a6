"""The simulator's one error type: a bad simulation request (names, starts, fault targets)."""


class SimError(ValueError):
    """A simulation setting or request is wrong; the message names it."""
