"""A run's result never depends on the other runs of its batch (docs/model.md §11: a diverged run
"never stops or poisons the other runs").

Healthy runs are batched with diverging ones (a huge ``k1`` or ``Gamma``, a huge initial
yaw rate) at several batch sizes -- one chunk of 2, 5 or 9 runs, two chunks of 136 -- and
at several positions (first, middle, last, the padded tail); every healthy run's metrics
and records must equal, bit for bit (NaN positions included), those of the same run alone.
The plant step is checked on its own too: its fast/direct RK4 choice is made per run.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import rel_err

import auvjax
from auvjax.vehicle import plant_step

DURATION = 0.05
SAVE_EVERY = 10
#: Healthy runs: name -> (k1, seed).
HEALTHY = {"h0": (4.0, 0), "h1": (5.0, 1), "h2": (6.0, 2)}
#: Diverging runs (each flagged within the horizon): name -> the field it breaks.
DIVERGING = ("k1", "gamma", "yaw")
#: Batches, one entry per run: 5 and 9 runs are one chunk each, 264 two chunks of 136 (the
#: last 8 lanes padded with copies of the last run).
LAYOUTS = {
    5: ["h1", "yaw", "h0", "gamma", "h2"],
    9: ["gamma", "h0", "h1", "h2", "k1", "h0", "h1", "h2", "yaw"],
    264: ["k1"] + ["h0", "h1", "h2"] * 45 + ["gamma"] + ["h0", "h1", "h2"] * 42 + ["yaw"],
}
assert all(len(names) == size for size, names in LAYOUTS.items())


#: How far a healthy run in a batch may be from itself alone: bit for bit where XLA compiles
#: both alike (the flags always are). On a 2-core Xeon under KVM (2026-12-17) the float64 run
#: of a batch of 5 whose neighbour takes the per-run RK4 branch came out 8.6e-15 apart in its
#: records, with 0.2.0's code as with this one: the branch's selection is compiled with other
#: floating-point contractions there. The runs' paths (diverged or not, when) stay exact.
RTOL = 1e-12  # max |difference| / max |value| per array (conftest.rel_err)


def _same(actual, expected, what: str) -> None:
    actual, expected = np.asarray(actual), np.asarray(expected)
    if np.issubdtype(expected.dtype, np.floating) and not np.array_equal(actual, expected, equal_nan=True):
        assert rel_err(actual, expected) < RTOL, (what, rel_err(actual, expected))  # relative to the array's scale
        return
    np.testing.assert_array_equal(actual, expected, err_msg=what)


def _batch(names: list[str]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Per-run overrides and seeds of the runs ``names`` (every run sets the same fields)."""
    base = auvjax.params_from_scenario(auvjax.paper_scenario())
    m = base.eta_init.shape[0]
    k1, gamma, nu_init, seeds = [], [], [], []
    for i, name in enumerate(names):
        gain, seed = HEALTHY.get(name, (5.0, 100 + i))
        k1.append(np.full((m, 3), 5e3 if name == "k1" else gain))
        gamma.append(np.full(m, 1e9) if name == "gamma" else np.asarray(base.Gamma, float))
        nu = np.array(base.nu_init, float)
        if name == "yaw":
            nu[:, 2] = 1e4  # a heading rate beyond the fast RK4 path's range, and above NU_LIMIT
        nu_init.append(nu)
        seeds.append(seed)
    return {"k1": np.stack(k1), "Gamma": np.stack(gamma), "nu_init": np.stack(nu_init)}, np.array(seeds)


def _simulate(names: list[str], x64: bool) -> auvjax.Result:
    batch, seeds = _batch(names)
    return auvjax.simulate_batch("paper", batch, seeds=seeds, duration=DURATION, save_every=SAVE_EVERY, x64=x64)


@pytest.fixture(scope="module")
def alone() -> dict[bool, dict[str, auvjax.Result]]:
    """Every healthy run alone (a batch of one), per dtype."""
    out = {x64: {name: _simulate([name], x64).run(0) for name in HEALTHY} for x64 in (False, True)}
    assert not any(r.metrics["diverged"] for runs in out.values() for r in runs.values())
    return out


@pytest.mark.parametrize(
    ("x64", "size"), [(False, 5), (False, 9), (False, 264), (True, 5), (True, 9)], ids=lambda v: str(v)
)
def test_healthy_runs_do_not_depend_on_their_neighbours(alone, x64: bool, size: int) -> None:
    names = LAYOUTS[size]
    res = _simulate(names, x64)
    for i, name in enumerate(names):
        run = res.run(i)
        if name in DIVERGING:
            assert run.metrics["diverged"], (i, name)
            continue
        ref = alone[x64][name]
        for key, value in ref.metrics.items():
            _same(run.metrics[key], value, f"run {i} ({name}) {key}")
        for key, value in ref.records.items():
            _same(run.records[key], value, f"run {i} ({name}) {key}")


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["float32", "float64"])
def test_plant_step_chooses_its_rk4_path_per_run(dtype) -> None:
    """Batch-minor RK4 (fast rotations) over 20 steps: a NaN run, or one with a heading rate
    that needs the direct rotations, changes no other run."""
    params = auvjax.params_from_scenario(auvjax.paper_scenario(), dtype)
    model = jax.tree.map(lambda x: np.asarray(x)[..., None], params.model)
    m, b = params.eta_init.shape[0], 8
    rng = np.random.default_rng(0)
    eta = (10.0 * rng.normal(size=(m, 3, b))).astype(dtype)
    nu = rng.normal(size=(m, 3, b)).astype(dtype)
    tau = (100.0 * rng.normal(size=(m, 3, b))).astype(dtype)
    nu[:, 2, 1] = 2e3  # above pi / (4 dt) = 785 rad/s: this run needs the direct rotations
    nu[1, 0, 2] = np.nan  # a diverged run

    @jax.jit
    def steps(eta, nu, tau):
        def one(state, _):
            return plant_step(model, *state, tau, jnp.zeros_like(tau), 1e-3, axis=1, rotations="shifted"), None

        return jax.lax.scan(one, (eta, nu), None, length=20)[0]

    together = steps(eta, nu, tau)
    for i in range(b):
        lane = slice(i, i + 1)
        alone = steps(eta[..., lane], nu[..., lane], tau[..., lane])
        for x, y in zip(together, alone, strict=True):
            np.testing.assert_array_equal(np.asarray(x)[..., lane], np.asarray(y), err_msg=f"run {i}")


@pytest.mark.parametrize("rows", [65, 120, 3000])
@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["float32", "float64"])
def test_long_sums_add_in_the_same_order_whatever_the_batch_width(rows: int, dtype) -> None:
    """``reduce_leading`` past its tree and ``mix`` past its unrolled terms: a lane's sum is the
    same bit for bit at every batch width (XLA's reduction over the leading axis is not: at
    120 rows its float32 sums at widths below 64 differ from those at 64 and above)."""
    from auvjax.layout import mix, reduce_leading

    rng = np.random.default_rng(rows)
    x = rng.standard_normal((rows, 3, 256)).astype(dtype)
    w = rng.standard_normal((5, rows, 256)).astype(dtype)
    widths = (8, 24, 64, 256)

    # One program for every width (one compile), each width's sum on its own copy of its lanes
    # (separate arguments: no width's result can be computed as a slice of another's).
    @jax.jit
    def every_width(xs, ws, xm):
        return [reduce_leading(a * a, 2) for a in xs], [mix(v, a) for v, a in zip(ws, xm, strict=True)]

    lanes = lambda a: [np.array(a[..., :b]) for b in widths]
    sums, mixes = every_width(lanes(x), lanes(w), lanes(x))
    sums = {b: np.asarray(v) for b, v in zip(widths, sums, strict=True)}
    mixes = {b: np.asarray(v) for b, v in zip(widths, mixes, strict=True)}
    for b in (8, 24, 64):
        np.testing.assert_array_equal(sums[b], sums[256][..., :b], err_msg=f"reduce_leading, width {b}")
        np.testing.assert_array_equal(mixes[b], mixes[256][..., :b], err_msg=f"mix, width {b}")
    np.testing.assert_allclose(
        sums[256], np.sum(x.astype(float) ** 2, axis=(0, 1)), rtol=1e-5 if dtype == np.float32 else 1e-12
    )
    np.testing.assert_allclose(
        mixes[256],
        np.einsum("ijb,jcb->icb", w.astype(float), x.astype(float)),
        rtol=1e-4 if dtype == np.float32 else 1e-10,
        atol=1e-4,
    )


@pytest.mark.parametrize("rows", [15, 165, 3000])
def test_finiteness_is_checked_per_lane_in_every_row(rows: int) -> None:
    """``reduce_leading(..., "all" / "any")`` (elementwise trees past 64 rows) and the held loop's
    ``_all_finite``: one non-finite entry, in any row of one run's lane, flags that run alone."""
    from auvjax.core import _all_finite
    from auvjax.layout import reduce_leading

    rng = np.random.default_rng(rows)
    x = rng.standard_normal((rows, 3, 24))
    bad_rows, bad_cols = rng.integers(0, rows, 24), rng.integers(0, 3, 24)
    bad_rows[[0, 3]], bad_cols[[0, 3]] = (rows - 1, 0), (2, 0)  # the last entry and the first
    flagged = np.arange(24) % 3 == 0  # every third run holds one NaN or inf
    for lane in np.nonzero(flagged)[0]:
        x[bad_rows[lane], bad_cols[lane], lane] = np.nan if lane % 2 else -np.inf
    finite = np.isfinite(x)
    tree = {"weights": x[None], "eta": np.zeros((5, 3, 24)), "k": np.zeros((), np.int32)}
    empty = {"a": np.zeros((0, 3, 24)), "b": np.zeros((5, 0, 24))}  # no entries: finite, as jnp.all says

    @jax.jit  # every check in one program (one compile)
    def checks(finite, not_finite, tree, one, other, empty):
        return (
            reduce_leading(finite, 2, "all"),
            reduce_leading(not_finite, 2, "any"),
            _all_finite(tree, (24,)),
            _all_finite({"w": one}, ()),
            _all_finite({"w": other}, ()),
            _all_finite(empty, (24,)),
        )

    all_, any_, lanes, one, other, none = checks(finite, ~finite, tree, x[..., 1], x[..., 0], empty)
    np.testing.assert_array_equal(all_, ~flagged)
    np.testing.assert_array_equal(any_, flagged)
    np.testing.assert_array_equal(lanes, ~flagged)
    assert bool(one) and not bool(other)
    np.testing.assert_array_equal(none, np.ones(24, bool))


@pytest.mark.parametrize("edges", [0, None], ids=["dense sums", "edge lists"])
def test_a_large_fleets_runs_do_not_depend_on_the_batch_size(edges) -> None:
    """40 followers (their sums run past the tree and unrolling limits), a graph per run: the
    first 8 runs of a batch of 72 (one chunk of 72) equal those runs alone (a chunk of 8),
    metrics and records, bit for bit, in float32."""
    from auvjax.fleet import fleet_scenario

    fleets = [fleet_scenario(40, seed=s) for s in range(4)]
    adjacency = np.stack([np.asarray(fleets[i % 4]["adjacency"], float) for i in range(72)])
    config = {} if edges is None else {"edges": edges}
    out = {
        b: auvjax.simulate_batch(
            fleets[0], {"adjacency": adjacency[:b]}, seeds=np.arange(b), duration=0.01, save_every=2, **config
        )
        for b in (8, 72)
    }
    for kind in ("metrics", "records"):
        for key, value in getattr(out[8], kind).items():
            np.testing.assert_array_equal(np.asarray(getattr(out[72], kind)[key])[:8], np.asarray(value), err_msg=key)
