"""The error every WOMD reader raises for a record that parses but breaks its contract.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations


class FieldError(ValueError):
    """A record that parses but breaks the ``Scenario`` contract; ``field`` names where."""

    def __init__(self, field: str, reason: str):
        self.field, self.reason = field, reason
        super().__init__(f"field '{field}': {reason}")
