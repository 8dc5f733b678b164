"""The built-in components, in one table: every law, vehicle, channel and actuator that ships
with auvjax, registered (:mod:`auvjax.registry`) when the package is imported.

The components' modules import neither the registry nor this table, so adding a built-in
is one row here; components of other packages come through entry points instead
(:func:`auvjax.registry.load_entry_points`).
"""

from __future__ import annotations

from . import registry
from .actuator import IdealActuator
from .channel import PerfectChannel
from .comm import CommChannel
from .fleet import parse_fleet_spec
from .laws import DOPNDSC, DSC, MBDSC, NDSC, PNDSC, OutputPNDSC
from .thrusters import Thrusters
from .vehicle import Model

#: ``(law, feedback, class)``.
LAWS = (
    ("pndsc", "state", PNDSC),
    ("ndsc", "state", NDSC),
    ("pndsc", "output", OutputPNDSC),
    ("dsc", "state", DSC),  # docs/model.md §17
    ("mbdsc", "state", MBDSC),
    ("dopndsc", "state", DOPNDSC),
)
#: ``(name, vehicle)``: the scenario key ``"vehicle"``.
VEHICLES = (("infante", Model),)
#: ``(kind, name, class)``: ``make_config(actuator=name, channel=name)``.
COMPONENTS = (
    ("actuator", "ideal", IdealActuator),
    ("actuator", "thrusters", Thrusters),
    ("channel", "perfect", PerfectChannel),
    ("channel", "comm", CommChannel),
)
#: ``(prefix, build)``: generated scenarios, named ``prefix:...`` (:func:`auvjax.load_scenario`).
SCENARIO_FAMILIES = (("fleet", parse_fleet_spec),)

for _name, _feedback, _cls in LAWS:
    registry.register_law(_name, _cls, _feedback)
for _name, _vehicle in VEHICLES:
    registry.register_vehicle(_name, _vehicle)
for _kind, _name, _cls in COMPONENTS:
    registry.register_component(_kind, _name, _cls)
for _prefix, _build in SCENARIO_FAMILIES:
    registry.register_scenario_family(_prefix, _build)
