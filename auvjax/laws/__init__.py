"""Containment laws, siblings behind one interface (:mod:`auvjax.laws.base`), registered by name.

A new law is one module with a class implementing :class:`~auvjax.laws.base.Law` and one
:func:`auvjax.registry.register_law` line, or an entry point (docs/extending.md); the
built-in laws are rows of :mod:`auvjax.builtins`.
"""

from __future__ import annotations

from ..registry import law_class
from .base import Law as Law
from .base import LawOutput as LawOutput
from .dopndsc import DOPNDSC as DOPNDSC
from .dsc import DSC as DSC
from .mbdsc import MBDSC as MBDSC
from .ndsc import NDSC as NDSC
from .output import OutputPNDSC as OutputPNDSC
from .pndsc import PNDSC as PNDSC


def make_law(law: str = "pndsc", feedback: str = "state", buffer_capacity: int = 1, **options) -> Law:
    """The registered law ``law`` with ``feedback`` (built in: ``pndsc``/``ndsc`` with ``state``,
    ``pndsc`` with ``output``, and docs/model.md §17's ``dsc``, ``mbdsc`` and ``dopndsc`` with ``state``), with its static options."""
    return law_class(law, feedback)(buffer_capacity=buffer_capacity, **options)
