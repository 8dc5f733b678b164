"""auvjax: batched, JAX-compiled simulator of adaptive neural containment control of AUVs.

Reproduces and extends Peng et al. (2015): PNDSC and NDSC with state feedback, PNDSC with
output feedback through a neural observer. See ``SPEC.md`` for the system definition.
"""

from .laws import NDSC as NDSC, OutputPNDSC as OutputPNDSC, PNDSC as PNDSC, make_law as make_law
from .params import SWEEPABLE as SWEEPABLE, Params as Params, params_from_scenario as params_from_scenario
from .rollout import RunConfig as RunConfig, rollout as rollout, run_batch as run_batch
from .scenario import (
    ScenarioError as ScenarioError,
    apply_overrides as apply_overrides,
    load_scenario as load_scenario,
    paper_scenario as paper_scenario,
    save_scenario as save_scenario,
    validate as validate,
)
from .simulate import Result as Result, enable_x64 as enable_x64, make_config as make_config
from .simulate import simulate as simulate, simulate_batch as simulate_batch

__version__ = "0.2.0"
