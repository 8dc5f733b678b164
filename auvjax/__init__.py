"""auvjax: batched, JAX-compiled simulator of adaptive neural containment control of AUVs.

Reproduces and extends Peng et al. (2015): PNDSC and NDSC with state feedback, PNDSC with
output feedback through a neural observer. See ``docs/model.md`` for the system definition.

Importing the package registers the built-in components (:mod:`auvjax.builtins`, one table).
"""

from . import builtins as builtins  # first: the built-in laws, vehicles, channels and actuators
from .core import RunConfig as RunConfig
from .core import rollout as rollout
from .engine import run_batch as run_batch
from .fleet import fleet_scenario as fleet_scenario
from .laws import NDSC as NDSC
from .laws import PNDSC as PNDSC
from .laws import OutputPNDSC as OutputPNDSC
from .laws import make_law as make_law
from .params import SWEEPABLE as SWEEPABLE
from .params import Params as Params
from .params import params_from_scenario as params_from_scenario
from .scenario import ScenarioError as ScenarioError
from .scenario import apply_overrides as apply_overrides
from .scenario import load_scenario as load_scenario
from .scenario import paper_scenario as paper_scenario
from .scenario import save_scenario as save_scenario
from .scenario import validate as validate
from .simulation import Result as Result
from .simulation import enable_x64 as enable_x64
from .simulation import make_config as make_config
from .simulation import simulate as simulate
from .simulation import simulate_batch as simulate_batch

__version__ = "0.2.0"
