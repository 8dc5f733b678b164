"""Names inside a study's output folder (see :mod:`auvjax.study.runner` for the layout).

Their own module so that the runner, the analysis and the report can all name them without
importing each other.
"""

from __future__ import annotations

#: Sub-folder with one sweep-engine folder per part, and the suprema.
STORE = "store"
#: The suprema file in ``STORE``.
SUPREMA = "suprema.nc"
#: The study's manifest at the top of the folder.
MANIFEST = "study.json"
