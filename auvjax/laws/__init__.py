"""Containment laws, siblings behind one interface (:mod:`auvjax.laws.base`)."""

from __future__ import annotations

from .base import Law as Law
from .base import LawOutput as LawOutput
from .ndsc import NDSC as NDSC
from .output import OutputPNDSC as OutputPNDSC
from .pndsc import PNDSC as PNDSC


def make_law(law: str = "pndsc", feedback: str = "state", buffer_capacity: int = 1, **options) -> Law:
    """The law named by ``law`` (``pndsc``/``ndsc``) and ``feedback`` (``state``/``output``)."""
    if feedback == "state":
        table = {"pndsc": PNDSC, "ndsc": NDSC}
        if law not in table:
            raise ValueError(f"unknown law {law!r}: choose one of {sorted(table)}")
        return table[law](buffer_capacity=buffer_capacity, **options)
    if feedback == "output":
        if law != "pndsc":
            raise ValueError(f"output feedback exists for law 'pndsc' only (got {law!r})")
        return OutputPNDSC(buffer_capacity=buffer_capacity, **options)
    raise ValueError(f"unknown feedback {feedback!r}: choose 'state' or 'output'")
