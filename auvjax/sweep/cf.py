"""CF-style metadata of the result store: ``units`` and ``long_name`` on every variable and
coordinate, so netCDF readers outside Python (MATLAB ``ncread``/``ncreadatt``, ncdump,
Panoply) see what each number is (CF conventions 1.10, section 3.1: ``units`` strings as
UDUNITS writes them, ``"1"`` for dimensionless values).

Contract::

    annotate(ds, sweep, records=False) -> ds        # in place, returns ds
    CONVENTIONS = "CF-1.10"

The units and names are :mod:`auvjax.quantities`' tables. Where a vector's components differ in unit (``tau_peak`` is N, N and N m over surge, sway,
yaw; the norm over (x, y, ψ) mixes m and rad) the ``units`` attribute gives the leading
unit and a ``comment`` says what is mixed, since CF has one unit per variable.
"""

from __future__ import annotations

import json
from typing import Any

from ..quantities import cf_attrs, table

CONVENTIONS = "CF-1.10"


def _axis(name: str) -> tuple[str, str]:
    entry = table("parameters").get(name)
    return (entry["units"], entry["long_name"]) if entry else ("1", name)


def _set(var: Any, units: str, long_name: str, comment: str = "") -> None:
    var.attrs["long_name"] = long_name
    if var.dtype.kind in "iufb":  # CF: no units on string labels
        var.attrs["units"] = units
    if comment:
        var.attrs["comment"] = comment


def annotate(ds: Any, sweep: Any, records: bool = False) -> Any:
    """Add ``units``/``long_name`` to every variable and coordinate of a store dataset
    (``records``: of ``records.nc``, whose variables are the saved samples)."""
    ds.attrs["Conventions"] = CONVENTIONS
    ds.attrs["sweep_dims"] = " ".join(sweep.dims)
    axes = {a.name: a for a in sweep.axes}
    for name, var in ds.data_vars.items():
        key = name.removeprefix("rec_")
        kind = "records" if records or name.startswith("rec_") else "metrics"
        attrs = cf_attrs(kind, key) or cf_attrs("parameters", key)
        _set(var, *(attrs or ("1", key.replace("_", " "), "")))
    for name, var in ds.coords.items():
        if name in axes:
            axis = axes[name]
            field = axis.attrs.get("field", name)
            units, long_name = _axis(field if field in table("parameters") else name)
            relative = bool(axis.attrs.get("relative", False))
            var.attrs["relative"] = int(relative)
            if relative:
                units, long_name = "1", f"{long_name}, as a factor on the base scenario's value"
                var.attrs["base_value"] = json.dumps(axis.attrs.get("base"))
            if "values" in axis.attrs:  # vector entries are labelled by index
                units = "1"
            _set(var, units, long_name)
        elif name in table("coords"):
            _set(var, *cf_attrs("coords", name))
        else:
            _set(var, *_axis(name))
    return ds
