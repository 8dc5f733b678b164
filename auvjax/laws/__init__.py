"""Containment laws, siblings behind one interface (:mod:`auvjax.laws.base`), registered by name.

A new law is one module with a class implementing :class:`~auvjax.laws.base.Law` and one
:func:`auvjax.registry.register_law` line (docs/extending.md).
"""

from __future__ import annotations

from ..registry import law_class, register_law
from .base import Law as Law
from .base import LawOutput as LawOutput
from .dopndsc import DOPNDSC as DOPNDSC
from .dsc import DSC as DSC
from .mbdsc import MBDSC as MBDSC
from .ndsc import NDSC as NDSC
from .output import OutputPNDSC as OutputPNDSC
from .pndsc import PNDSC as PNDSC

register_law("pndsc", PNDSC, "state")
register_law("ndsc", NDSC, "state")
register_law("pndsc", OutputPNDSC, "output")
register_law("dsc", DSC, "state")
register_law("mbdsc", MBDSC, "state")
register_law("dopndsc", DOPNDSC, "state")


def make_law(law: str = "pndsc", feedback: str = "state", buffer_capacity: int = 1, **options) -> Law:
    """The registered law ``law`` with ``feedback`` (built in: ``pndsc``/``ndsc`` with ``state``,
    ``pndsc`` with ``output``, and docs/model.md §17's ``dsc``, ``mbdsc`` and ``dopndsc`` with ``state``), with its static options."""
    return law_class(law, feedback)(buffer_capacity=buffer_capacity, **options)
