"""CF-style metadata of the result store: ``units`` and ``long_name`` on every variable and
coordinate, so netCDF readers outside Python (MATLAB ``ncread``/``ncreadatt``, ncdump,
Panoply) see what each number is (CF conventions 1.10, section 3.1: ``units`` strings as
UDUNITS writes them, ``"1"`` for dimensionless values).

Contract::

    annotate(ds, sweep, records=False) -> ds        # in place, returns ds
    CONVENTIONS = "CF-1.10"

Where a vector's components differ in unit (``tau_peak`` is N, N and N m over surge, sway,
yaw; the norm over (x, y, ψ) mixes m and rad) the ``units`` attribute gives the leading
unit and a ``comment`` says what is mixed, since CF has one unit per variable.
"""

from __future__ import annotations

import json
from typing import Any

CONVENTIONS = "CF-1.10"

_NORM = "Euclidean norm over (x, y, psi): m and rad mixed, as SPEC section 11 defines it"
_FORCE = "Euclidean norm over (surge, sway, yaw): N and N m mixed"

#: metric -> (units, long_name, comment or "")
METRICS: dict[str, tuple[str, str, str]] = {
    "e_tail_max": ("m", "containment error: max over the tail window of max_i |e_i| (empirical ultimate bound)", _NORM),
    "exy_tail_max": ("m", "containment error in (x, y): max over the tail window of max_i |e_i,xy|", ""),
    "z1_tail_max": ("m", "surface error z_i1: max over the tail window of max_i |z_i1|", _NORM),
    "e_peak": ("m", "containment error: max over the whole run of max_i |e_i|", _NORM),
    "settle_time": ("s", "last time at which max_i |e_i| exceeds the settling threshold (0: never)", ""),
    "hull_dist_tail_max": ("m", "distance in (x, y) to the leaders' convex hull: max over the tail and followers", ""),
    "hull_dist_tail_max_per_follower": ("m", "distance in (x, y) to the leaders' convex hull: max over the tail", ""),
    "inside_hull_frac": ("1", "fraction of tail samples with every follower inside the leaders' hull", ""),
    "nn_err_transient_max": ("N", "NN approximation error |W^T phi - f|: max over the transient window", _FORCE),
    "nn_err_tail_rms": ("N", "NN approximation error |W^T phi - f|: RMS over the tail window", _FORCE),
    "w_dot_l2": (
        "s-1/2",
        "truncated L2 norm of the weight derivative, sqrt(sum_k |W_k - W_k-1|_F^2 / dt)",
        "weights carry the unit of f (N, N m) over the basis (dimensionless)",
    ),
    "tau_peak": ("N", "peak |tau| per axis", "surge and sway in N, yaw in N m"),
    "tau_energy": ("N2 s", "control energy, integral of |tau|^2 dt", "yaw contributes N2 m2 s"),
    "diverged": ("1", "run diverged (non-finite value, |nu| > 1e3 or |e| > 1e6); its other metrics are NaN", ""),
    "diverged_at": ("s", "time at which the run diverged (NaN: never)", ""),
    "obs_err_tail_max": (
        "m s-1",
        "observer velocity error |nu_hat - nu|: max over the tail window",
        "surge and sway in m/s, yaw in rad/s",
    ),
    "eta_obs_err_tail_max": ("m", "observer position error |eta_hat - eta|: max over the tail window", _NORM),
    "adjacency": ("1", "adjacency weight a_ij of the run's topology (receiver i hears sender j)", ""),
}

#: record (without ``rec_``) -> (units, long_name, comment)
RECORDS: dict[str, tuple[str, str, str]] = {
    "eta": ("m", "follower pose eta = (x, y, psi)", "psi in rad"),
    "nu": ("m s-1", "follower body velocity nu = (u, v, r)", "r in rad/s"),
    "e": ("m", "containment error e_i", "yaw component in rad"),
    "z1": ("m", "surface error z_i1", "yaw component in rad"),
    "f": ("N", "lumped unknown dynamics f_i (13)", "yaw in N m"),
    "f_hat": ("N", "NN estimate W^T phi of f_i", "yaw in N m"),
    "tau": ("N", "control input tau_i", "yaw in N m"),
    "nu_hat": ("m s-1", "predictor / observer velocity nu_hat", "r in rad/s"),
    "eta_hat": ("m", "observer pose eta_hat", "psi in rad"),
    "leaders": ("m", "leader pose phi_l = (x, y, psi)", "psi in rad"),
}

#: field / axis -> (units, long_name)
AXES: dict[str, tuple[str, str]] = {
    "k1": ("s-1", "virtual-control gain k_i1"),
    "k2": ("kg s-1", "control gain k_i2"),
    "xi_gain": ("kg s-1", "predictor gain xi_i"),
    "K1_observer": ("s-1", "observer gain K_i1"),
    "K2_observer": ("s-2", "observer gain K_i2"),
    "Gamma": ("1", "NN adaptation gain Gamma_i"),
    "kappa": ("1", "iterative update factor kappa_i"),
    "gamma_filter": ("s", "first-order filter time constant gamma_i"),
    "td_steps": ("1", "update delay t_d in steps of dt"),
    "leader_offsets": ("m", "leader offsets o_l (entry index)"),
    "dist_rate": ("s-1", "disturbance rate c"),
    "dist_std": ("N", "disturbance stationary standard deviation"),
    "eta_init": ("m", "initial pose eta(0) (entry index)"),
    "nu_init": ("m s-1", "initial velocity nu(0) (entry index)"),
    "model.mass": ("kg", "vehicle mass m_ii (entry index)"),
    "model.damping_linear": ("kg s-1", "linear damping (entry index)"),
    "model.damping_quadratic": ("kg m-1", "quadratic damping (entry index)"),
    "model.restoring": ("N", "restoring force g (entry index)"),
    "seed": ("1", "disturbance replicate (its key is run_key(seed, replicate or run))"),
    "model_scale": ("1", "factor on each follower's mass and damping"),
    "topology": ("1", "communication topology (name, or random family index)"),
    "controller": ("1", "control law / feedback [options]"),
}

_OTHER_COORDS: dict[str, tuple[str, str]] = {
    "run": ("1", "global run index (C order over controller x axes)"),
    "time": ("s", "simulation time"),
    "dof": ("1", "degree of freedom (surge, sway, yaw)"),
    "follower": ("1", "follower vehicle"),
    "leader": ("1", "leader"),
    "receiver": ("1", "receiving node"),
    "sender": ("1", "sending node"),
}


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
        table = RECORDS if records or name.startswith("rec_") else METRICS
        units, long_name, comment = table.get(key, ("1", key.replace("_", " "), ""))
        _set(var, units, long_name, comment)
    for name, var in ds.coords.items():
        if name in axes:
            axis = axes[name]
            units, long_name = AXES.get(axis.attrs.get("field", name), AXES.get(name, ("1", name)))
            relative = bool(axis.attrs.get("relative", False))
            var.attrs["relative"] = int(relative)
            if relative:
                units, long_name = "1", f"{long_name}, as a factor on the base scenario's value"
                var.attrs["base_value"] = json.dumps(axis.attrs.get("base"))
            if "values" in axis.attrs:  # vector entries are labelled by index
                units = "1"
            _set(var, units, long_name)
        elif name in _OTHER_COORDS:
            _set(var, *_OTHER_COORDS[name])
        else:
            _set(var, *AXES.get(name, ("1", name)))
    return ds
