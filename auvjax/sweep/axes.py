"""Sweep axes: each turns one ``[axes]`` entry of a sweep file into coordinate labels and
per-entry values of the ``Params`` fields it sets.

An :class:`Axis` of ``n`` entries has ``labels`` ``(n,)`` (the coordinate in the result
store) and ``fields``: field name -> ``(n, *per_run_shape)`` values. Kinds:

* a batchable field (any of :data:`auvjax.params.SWEEPABLE` but ``adjacency``), e.g.
  ``k1 = [2, 5, 10]``, ``Gamma = { logspace = [3, 5, 5] }`` (exponents, as
  ``numpy.logspace``), ``k1 = { linspace = [1, 10, 10] }``; an entry is a scalar (every
  follower and axis), a 3-vector (per axis) or an M-vector (per follower); with
  ``relative = true`` the entries multiply the scenario's value (``xi_gain`` of the paper is
  (2000, 2500, 800), so ``xi_gain = { values = [0.5, 1, 2], relative = true }`` scales it);
  ``also = ["actuators.rate_max"]`` scales the listed fields by the same factors (one axis,
  several fields: a thruster's size scales its saturation and its rate limit together);
* the random initial state's parameters by their scenario keys (:mod:`auvjax.initial`:
  ``initial.offset_scale``, ``initial.random.position_radius``, ``initial.random.heading``,
  ``initial.random.velocity``, ``initial.predictor_blend``), once the scenario names one of
  them: each run draws its own initial state from its key, so with a ``seed`` axis the
  initial state is a distribution (the same draw for every law of a paired sweep);
* ``seed``: Monte Carlo replicates, ``{ count = N }`` or a list of integers;
* ``model_scale``: factor on each follower's mass and damping (heterogeneity or model
  mismatch between followers; the controller knows M, docs/model.md §3), scalars, M-vectors, or
  ``{ random = { count, seed, spread } }`` with factors uniform in ``[1-spread, 1+spread]``;
* ``topology``: named graphs (``"base"`` is the scenario's, others come from the file's
  ``[topologies]`` table) and/or a random family ``{ random = { count, seed, p, p_leader } }``
  (:mod:`auvjax.sweep.topology`), and/or the families of large fleets, built from the
  scenario's start positions (followers' ``initial.eta``, leaders' offsets; an axis over
  ``eta_init`` does not move them; :mod:`auvjax.fleet`): ``knn = { k, count, seed }``
  (every follower hears its ``k`` nearest nodes, distance ties broken at random; each leader
  nobody hears is heard by its nearest follower) and ``geometric = { range, p, count, seed }``
  (every node within ``range`` metres, each link kept with probability ``p``, default 1).
  ``count`` defaults to 1 and ``seed`` to 0; topology ``i`` is drawn from
  ``default_rng([seed, i])``, and Assumption 1 is enforced by repair (k-NN: always possible,
  each follower keeps ``k`` in-neighbours; range: a range too short is refused, naming the
  shortest that connects). A family of ``count > 1`` identical graphs (k-NN without distance
  ties, range with ``p = 1``) is refused. Either key also takes a list of tables
  (``knn = [{ k = 2 }, { k = 4 }]``); labels are ``knn-k3-000``, ``geometric-r8-000``,
  ``geometric-r8-p0.5-000``.

Values are checked here, before anything runs, with the rules of
:func:`auvjax.simulation.validate_batch`; errors name the file, key and line. Sizes are checked
before anything is allocated: a ``linspace``/``logspace``/``count`` axis holds at most
:data:`MAX_AXIS_BYTES` of entries, ``logspace`` exponents stay within float64, seed entries
within the uint32 of the disturbance keys, ``td_steps`` within the int32 step counter;
``relative`` is a TOML boolean.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ..comm_scenario import FIELDS as COMM_FIELDS
from ..comm_scenario import max_delay_steps, uses_comm
from ..initial import FIELDS as INITIAL_FIELDS
from ..initial import uses_initial
from ..initial import value_problems as initial_value_problems
from ..params import SWEEPABLE
from ..scenario import ScenarioError, validate
from .fields import base_value
from .toml import SweepError, where
from .topology import geometric_topologies, knn_topologies, parse_edges, random_topologies

#: Axes that are not a single ``Params`` field.
SPECIAL = ("seed", "topology", "model_scale")
#: Every valid axis name.
AXIS_NAMES = SPECIAL + tuple(f for f in SWEEPABLE if f != "adjacency")


def axis_names(scenario: Mapping[str, Any] | None = None) -> tuple[str, ...]:
    """Every valid axis name for ``scenario``: :data:`AXIS_NAMES` with the gains of registered
    laws and the fields of the scenario's vehicle (:func:`auvjax.sweep.fields.sources`)."""
    from .fields import sources

    return SPECIAL + tuple(f for f in sources(scenario) if f != "adjacency")


#: Fields that ``model_scale`` multiplies.
MODEL_SCALED = ("model.mass", "model.damping_linear", "model.damping_quadratic")
#: Fields whose values may be zero but not negative (the rest of the rules are validate_batch's).
NONNEGATIVE = ("dist_std", "model.damping_linear", "model.damping_quadratic")
#: Most memory the entries of one axis may take (labels and per-entry values, float64).
MAX_AXIS_BYTES = 2**28
#: Largest seed-axis entry (and sweep seed, run index): disturbance keys are ``run_key(uint32, uint32)``.
MAX_KEY = 2**32 - 1
#: Largest ``td_steps``: the engine's step counter is int32.
MAX_TD_STEPS = 2**31 - 1
#: Largest ``logspace`` exponent (float64 reaches about 1.8e308).
MAX_EXPONENT = float(np.log10(np.finfo(np.float64).max))


@dataclasses.dataclass(frozen=True, eq=False)
class Axis:
    """One sweep axis (module docstring). ``attrs`` is JSON-compatible metadata for the store."""

    name: str
    labels: np.ndarray
    fields: Mapping[str, np.ndarray]
    attrs: Mapping[str, Any]

    @property
    def size(self) -> int:
        return int(self.labels.shape[0])


@dataclasses.dataclass(frozen=True)
class Context:
    """What axis builders need: the base scenario, named topologies and where errors point."""

    scenario: Mapping[str, Any]
    topologies: Mapping[str, Any]
    path: Any
    text: str | None

    def error(self, key: str, problem: str) -> SweepError:
        return SweepError(f"{where(self.path, self.text, key)}: {problem}")


def _table(spec: Any, key: str, ctx: Context, allowed: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(spec, dict):
        spec = {"values": spec}
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise ctx.error(key, f"unknown key(s) {unknown}; valid here: {list(allowed)}")
    return spec


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _count(count: int, entry_bytes: int, key: str, ctx: Context, what: str) -> None:
    """Refuse an axis of ``count`` entries of ``entry_bytes`` each beyond :data:`MAX_AXIS_BYTES`."""
    limit = MAX_AXIS_BYTES // max(1, entry_bytes)
    if count > limit:
        raise ctx.error(
            key,
            f"{what} {count} is too large: an entry takes {entry_bytes} B, so an axis holds at most "
            f"{limit} entries ({MAX_AXIS_BYTES // 2**20} MiB); use fewer",
        )


def _entry_bytes(ctx: Context, name: str) -> int:
    """Memory of one entry of a field axis: its label and its per-run value (float64)."""
    return 8 + 8 * math.prod(base_value(ctx.scenario, name).shape)


def _numbers(spec: dict[str, Any], key: str, ctx: Context, entry_bytes: int = 8) -> np.ndarray:
    """Entries of ``values``, ``linspace = [a, b, n]`` or ``logspace = [a, b, n]`` (exactly one);
    a count is checked (:func:`_count`, ``entry_bytes`` per entry) before anything is built."""
    given = [k for k in ("values", "linspace", "logspace") if k in spec]
    if len(given) != 1:
        raise ctx.error(key, f"give exactly one of values, linspace, logspace (got {given or 'none'})")
    how, raw = given[0], spec[given[0]]
    if how == "values":
        raw = raw if isinstance(raw, list) else [raw]
        try:  # entries may mix shapes (a scalar next to a per-follower list): broadcast to the largest
            entries = [np.asarray(v, float) for v in raw]
            widest = max((e.shape for e in entries), key=len, default=())
            values = np.stack([np.broadcast_to(e, widest) for e in entries]) if entries else np.zeros(0)
        except (TypeError, ValueError):
            raise ctx.error(key, f"values must be numbers or lists of numbers of one shape (got {raw!r})") from None
    else:
        ok = isinstance(raw, list) and len(raw) == 3 and all(_number(x) and math.isfinite(x) for x in raw)
        if not ok or raw[2] != int(raw[2]) or raw[2] < 0:
            raise ctx.error(key, f"{how} must be [start, stop, count] with an integer count (got {raw!r})")
        _count(int(raw[2]), entry_bytes, key, ctx, f"{how} count")
        if how == "logspace" and max(raw[0], raw[1]) > MAX_EXPONENT:
            raise ctx.error(
                key,
                f"logspace {raw!r} reaches 1e{max(raw[0], raw[1]):g}, beyond float64 (about 1.8e308): "
                f"exponents must be <= {MAX_EXPONENT:.5g}",
            )
        with np.errstate(all="ignore"):  # an overflow is reported below, in one line, not as a warning
            values = (np.linspace if how == "linspace" else np.logspace)(raw[0], raw[1], int(raw[2]))
    if values.shape[0] == 0:
        raise ctx.error(key, "the axis is empty; give at least one value")
    if not np.all(np.isfinite(values)):
        raise ctx.error(key, "values must be finite")
    return values


def _per_run(values: np.ndarray, base: np.ndarray, key: str, ctx: Context) -> np.ndarray:
    """Broadcast entries ``(n, *e)`` to ``(n, *base.shape)``: scalar, per axis or per follower."""
    n, entry, shape = values.shape[0], values.shape[1:], base.shape
    m = int(ctx.scenario["n_followers"])
    if entry == shape:
        return values
    if entry == ():
        return np.broadcast_to(values.reshape((n,) + (1,) * len(shape)), (n,) + shape).copy()
    if len(shape) == 2 and shape[0] == m and entry == (m,):  # one value per follower
        return np.broadcast_to(values[:, :, None], (n,) + shape).copy()
    if len(shape) == 2 and shape[0] < shape[1] and entry == (shape[1], shape[1]):  # an N x N link matrix
        return np.ascontiguousarray(values[:, : shape[0]])
    if len(shape) == 2 and entry == shape[1:]:  # one value per axis (x, y, psi)
        return np.broadcast_to(values[:, None, :], (n,) + shape).copy()
    accepted = [(), shape] + ([(m,), shape[1:]] if len(shape) == 2 else [])
    raise ctx.error(key, f"an entry has shape {entry}; expected one of {accepted}")


def _label(values: np.ndarray, attrs: dict[str, Any]) -> np.ndarray:
    """Scalar entries label themselves; vector entries are labelled 0..n-1 (values kept in attrs)."""
    if values.ndim == 1:
        return values
    attrs["values"] = values.tolist()
    return np.arange(values.shape[0])


def _check(fields: Mapping[str, np.ndarray], key: str, ctx: Context) -> None:
    from ..simulation import validate_batch  # same rules as a batch run

    m = int(ctx.scenario["n_followers"])
    capacity = int(np.max(fields["td_steps"])) if "td_steps" in fields else 1
    max_delay = max_delay_steps(ctx.scenario) if uses_comm(ctx.scenario) else 0
    try:
        validate_batch(fields, m, max(capacity, 1), max_delay)
    except ScenarioError as exc:
        problem = str(exc).removeprefix("invalid batch: ").replace("(runs ", "(entries ")
        raise ctx.error(key, problem) from None
    for name in NONNEGATIVE:
        if name in fields and np.any(fields[name] < 0):
            raise ctx.error(key, f"{name}: values must be >= 0")
    for name in set(fields) & set(INITIAL_FIELDS):  # the random initial state's bounds (auvjax.initial)
        problems = initial_value_problems(name, fields[name])
        if problems:
            raise ctx.error(key, problems[0])


def field_axis(name: str, spec: Any, ctx: Context) -> Axis:
    key = f"axes.{name}"
    spec = _table(spec, key, ctx, ("values", "linspace", "logspace", "relative", "also"))
    relative = spec.get("relative", False)
    if not isinstance(relative, bool):
        raise ctx.error(key, f"relative must be true or false (a TOML boolean; got {relative!r})")
    also = spec.get("also", [])
    fields = set(axis_names(ctx.scenario)) - {"seed", "topology", "model_scale", "td_steps", name}
    if also and (not relative or not isinstance(also, list) or any(a not in fields for a in also)):
        raise ctx.error(
            f"{key}.also",
            "also lists other fields scaled by the same factors, and needs relative = true "
            f"(got also = {also!r}; fields: {', '.join(sorted(fields))})",
        )
    from ..simulation import inert_field

    for other in also:
        if why := inert_field(ctx.scenario, other):
            raise ctx.error(f"{key}.also", f"scales a field that changes nothing: {why}")
    values = _numbers(spec, key, ctx, _entry_bytes(ctx, name))
    base = base_value(ctx.scenario, name)
    attrs: dict[str, Any] = {"kind": "field", "field": name}
    if name == "td_steps":
        if relative or np.any(values != np.round(values)) or np.any(values < 1):
            raise ctx.error(key, "td_steps entries must be integers >= 1 (relative is not allowed)")
        if np.any(values > MAX_TD_STEPS):
            raise ctx.error(
                key,
                f"td_steps entries must be <= {MAX_TD_STEPS} (2**31-1: the step counter is int32; "
                f"got {float(np.max(values)):.4g})",
            )
        labels = values.astype(int)
        return Axis(name, labels, {name: labels.copy()}, attrs)
    full = _per_run(values, base, key, ctx)
    if relative:
        full = full * base
        attrs.update(relative=True, base=base.tolist())
    out = {name: full}
    if also:
        if values.ndim != 1:
            raise ctx.error(f"{key}.also", "also needs scalar entries (one factor per entry)")
        for other in also:
            other_base = base_value(ctx.scenario, other)
            out[other] = values.reshape((-1,) + (1,) * other_base.ndim) * other_base
        attrs["also"] = list(also)
    _check(out, key, ctx)
    return Axis(name, _label(values, attrs), out, attrs)


def seed_axis(name: str, spec: Any, ctx: Context) -> Axis:
    key = f"axes.{name}"
    if isinstance(spec, dict) and "count" in spec:
        spec = _table(spec, key, ctx, ("count",))
        count = spec["count"]
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise ctx.error(key, f"count must be an integer >= 1 (got {count!r})")
        _count(count, 8, key, ctx, "seed count")
        labels = np.arange(count)
    else:
        values = _numbers(_table(spec, key, ctx, ("values", "linspace")), key, ctx)
        if values.ndim != 1 or np.any(values != np.round(values)) or np.any(values < 0):
            raise ctx.error(key, "seed entries must be integers >= 0 (or use { count = N })")
        if np.any(values > MAX_KEY):
            raise ctx.error(
                key,
                f"seed entries must be <= {MAX_KEY} (disturbance keys take a uint32; got {float(np.max(values)):.10g})",
            )
        labels = values.astype(np.int64)
    return Axis(name, labels, {}, {"kind": "seed"})


def model_scale_axis(name: str, spec: Any, ctx: Context) -> Axis:
    key = f"axes.{name}"
    m = int(ctx.scenario["n_followers"])
    attrs: dict[str, Any] = {"kind": "model_scale", "fields": list(MODEL_SCALED)}
    if isinstance(spec, dict) and "random" in spec:
        spec = _table(spec, key, ctx, ("random",))
        rnd = _table(spec["random"], f"{key}.random", ctx, ("count", "seed", "spread"))
        count, seed, spread = rnd.get("count"), rnd.get("seed", 0), rnd.get("spread")
        ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (count, seed))
        if not ints or count < 1 or seed < 0 or not _number(spread) or not 0 <= spread < 1:
            raise ctx.error(
                key, "random needs count (integer >= 1), spread (0 <= spread < 1) and optionally seed (integer >= 0)"
            )
        _count(count, 8 + 8 * m * (1 + 3 * len(MODEL_SCALED)), key, ctx, "random count")
        factors = np.random.default_rng([int(seed), 1]).uniform(1 - spread, 1 + spread, (count, m))
        attrs["random"] = {"count": count, "seed": int(seed), "spread": float(spread)}
    else:
        entry = 8 + 8 * m * (1 + 3 * len(MODEL_SCALED))
        factors = _numbers(_table(spec, key, ctx, ("values", "linspace", "logspace")), key, ctx, entry)
    if factors.ndim == 2 and factors.shape[1] != m or factors.ndim > 2:
        raise ctx.error(key, f"an entry is a scalar or one factor per follower ({m}); got shape {factors.shape[1:]}")
    if np.any(factors <= 0):
        raise ctx.error(key, "model_scale factors must be > 0")
    per_follower = factors if factors.ndim == 2 else np.broadcast_to(factors[:, None], (len(factors), m))
    fields = {f: per_follower[:, :, None] * base_value(ctx.scenario, f) for f in MODEL_SCALED}
    labels = factors if factors.ndim == 1 else np.arange(len(factors))
    if factors.ndim == 2:
        attrs["values"] = factors.tolist()
    return Axis(name, labels, fields, attrs)


def topology_axis(name: str, spec: Any, ctx: Context) -> Axis:
    key = f"axes.{name}"
    if not isinstance(spec, dict):
        spec = {"values": spec}
    spec = _table(spec, key, ctx, ("values", "random", "knn", "geometric"))
    m, n_leaders = int(ctx.scenario["n_followers"]), int(ctx.scenario["n_leaders"])
    n = m + n_leaders
    labels: list[str] = []
    mats: list[np.ndarray] = []
    names = spec.get("values", [])
    names = names if isinstance(names, list) else [names]
    valid = ["base"] + sorted(ctx.topologies)
    for label in names:
        if label == "base":
            a = np.asarray(ctx.scenario["adjacency"], float)
        elif label in ctx.topologies:
            raw = ctx.topologies[label]
            try:
                a = parse_edges(raw, m, n) if isinstance(raw, str) else np.asarray(raw, float)
            except ValueError as exc:
                raise ctx.error(f"topologies.{label}", str(exc)) from None
            try:  # the scenario's own graph checks (docs/model.md §2), which name the followers concerned
                validate(dict(ctx.scenario, adjacency=a.tolist()))
            except ScenarioError as exc:
                raise ctx.error(
                    f"topologies.{label}", str(exc).replace("invalid scenario", "invalid topology")
                ) from None
        else:
            raise ctx.error(key, f"unknown topology {label!r}; valid names: {valid} (define more in [topologies])")
        labels.append(str(label))
        mats.append(a)
    attrs: dict[str, Any] = {"kind": "topology"}
    if "random" in spec:
        rnd = _table(spec["random"], f"{key}.random", ctx, ("count", "seed", "p", "p_leader"))
        count, seed, p, p_leader = rnd.get("count"), rnd.get("seed", 0), rnd.get("p"), rnd.get("p_leader")
        probs_ok = all(x is None or (_number(x) and 0 < x <= 1) for x in (p, p_leader))
        ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (count, seed))
        if not ints or count < 1 or seed < 0 or p is None or not probs_ok:
            raise ctx.error(
                key, "random needs count (integer >= 1), p (0 < p <= 1), optionally p_leader and seed (integer >= 0)"
            )
        _count(count, 8 * n * n + 4 * len(f"random-{count:03d}"), key, ctx, "random count")
        try:
            family = random_topologies(m, n_leaders, count, int(seed), float(p), p_leader)
        except ValueError as exc:
            raise ctx.error(key, str(exc)) from None
        labels += [f"random-{k:03d}" for k in range(count)]
        mats += list(family)
        attrs["random"] = {"count": count, "seed": int(seed), "p": float(p), "p_leader": p_leader}
    for family in ("knn", "geometric"):
        if family in spec:
            fam_labels, fam_mats, attrs[family] = _position_family(family, spec[family], f"{key}.{family}", ctx)
            taken = sorted(set(fam_labels) & set(labels))
            if taken:
                raise ctx.error(
                    f"{key}.{family}", f"topology labels {taken[:3]} appear twice: give each table other parameters"
                )
            labels += fam_labels
            mats += fam_mats
    if not mats:
        raise ctx.error(
            key, "the axis is empty; name topologies in values and/or give a random, knn or geometric family"
        )
    return Axis(name, np.asarray(labels), {"adjacency": np.stack(mats)}, attrs)


def _position_family(family: str, spec: Any, key: str, ctx: Context) -> tuple[list[str], list[np.ndarray], list]:
    """Labels, adjacencies and attrs of a ``knn`` or ``geometric`` family (module docstring):
    one table or a list of tables."""
    n = int(ctx.scenario["n_followers"]) + int(ctx.scenario["n_leaders"])
    tables = spec if isinstance(spec, list) and spec else [spec]
    params = ("count", "seed", "k") if family == "knn" else ("count", "seed", "range", "p")
    need = (
        f"knn needs k (an integer in [1, {n - 1}]), optionally count (integer >= 1) and seed (integer >= 0)"
        if family == "knn"
        else "geometric needs range (metres, > 0), optionally p (0 < p <= 1), count (integer >= 1) and seed "
        "(integer >= 0)"
    )
    labels: list[str] = []
    mats: list[np.ndarray] = []
    attrs: list[dict[str, Any]] = []
    for table in tables:
        if not isinstance(table, dict):
            raise ctx.error(key, f"{need} (got {table!r})")
        table = _table(table, key, ctx, params)
        count, seed = table.get("count", 1), table.get("seed", 0)
        ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (count, seed))
        if not ints or count < 1 or seed < 0:
            raise ctx.error(key, need)
        _count(count, 8 * n * n + 32, key, ctx, f"{family} count")
        if family == "knn":
            k = table.get("k")
            if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= n - 1:
                raise ctx.error(key, f"{need} (got k = {k!r})")
            family_mats, placed = knn_topologies(ctx.scenario, count, int(seed), k)
            name, entry = f"knn-k{k}", {"count": count, "seed": int(seed), "k": k}
            if count > 1 and all(np.array_equal(a, family_mats[0]) for a in family_mats[1:]):
                raise ctx.error(
                    key,
                    f"all {count} topologies are the same graph (the start positions have no distance ties to break "
                    "at random): use count = 1",
                )
        else:
            comm_range, p = table.get("range"), table.get("p", 1.0)
            ok = _number(comm_range) and math.isfinite(comm_range) and comm_range > 0 and _number(p) and 0 < p <= 1
            if not ok:
                raise ctx.error(key, f"{need} (got range = {comm_range!r}, p = {p!r})")
            if count > 1 and p == 1:
                raise ctx.error(key, f"with p = 1 all {count} topologies are the same graph: use count = 1, or p < 1")
            try:
                family_mats, placed = geometric_topologies(ctx.scenario, count, int(seed), float(comm_range), float(p))
            except ValueError as exc:
                raise ctx.error(key, str(exc)) from None
            name = f"geometric-r{comm_range:g}" + (f"-p{p:g}" if p < 1 else "")
            entry = {"count": count, "seed": int(seed), "range": float(comm_range), "p": float(p)}
        new = [f"{name}-{i:03d}" for i in range(count)]
        if set(new) & set(labels):
            raise ctx.error(key, f"two tables give the topologies {new[0]}...: give each table other parameters")
        labels += new
        mats += list(family_mats)
        attrs.append(entry | {"links_placed": [int(x) for x in placed]})
    return labels, mats, attrs


def build_axis(name: str, spec: Any, ctx: Context) -> Axis:
    """The axis called ``name`` from its sweep-file ``spec`` (module docstring)."""
    builders: dict[str, Callable[[str, Any, Context], Axis]] = {
        "seed": seed_axis,
        "topology": topology_axis,
        "model_scale": model_scale_axis,
    }
    if name in builders:
        return builders[name](name, spec, ctx)
    names = axis_names(ctx.scenario)
    from ..simulation import inert_field

    if name in names and (why := inert_field(ctx.scenario, name)):
        raise ctx.error(f"axes.{name}", f"an axis that changes nothing: {why}")
    if name in names:
        return field_axis(name, spec, ctx)
    hint = " (sweep graphs with the 'topology' axis)" if name == "adjacency" else ""
    if name.startswith(("actuators.", "gains.anti_windup.")):
        hint = " (thruster limits are off: give the scenario an actuators table, e.g. set = ['actuators.tau_max=540'])"
    if name in INITIAL_FIELDS and not uses_initial(ctx.scenario):
        hint = (
            " (the random initial state is off: name one of its keys in the scenario, e.g. "
            "set = ['initial.offset_scale=1'])"
        )
    if name in COMM_FIELDS and not uses_comm(ctx.scenario):
        hint = " (the channel of docs/model.md §15 is off: give the scenario a comm table, e.g. set = ['comm.max_delay_steps=500'])"
    raise ctx.error(f"axes.{name}", f"unknown axis {name!r}{hint}; valid axes: {list(names)}")
