"""``benchmarks/opcount.py`` counts what a step loop computes, per run-step, from the compiled HLO.

Its figures back the speed and gradient bounds in README: here it reads a small compiled
loop whose work is known, so a miscounted loop width, a branch counted twice, a missed
fusion or a data move counted as an operation all fail.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
from conftest import REPO_ROOT

from auvjax.layout import materialize

sys.path.insert(0, str(REPO_ROOT))
from benchmarks.opcount import computations, count_ops, step_loops

LANES, STEPS = 48, 7


def _program():
    """A loop of ``STEPS`` steps on ``(3, LANES)`` carries: per run-step 3 x (multiply, add) and
    3 tanh, one stored value (``materialize``: a conditional with two empty branches), one
    rare branch (a conditional whose other branch does 3 x 4 more operations), and data moves."""

    def body(carry, _):
        x, y = carry
        a = materialize(x * 0.5 + y)  # 2 ops x 3 elements
        b = jnp.tanh(a)  # 3 transcendental
        flip = jnp.concatenate([b[1:], b[:1]])  # a move, not an operation
        y = jax.lax.cond(
            jnp.all(jnp.abs(flip) < 10.0), lambda v: v, lambda v: jnp.sin(v) * 2.0 + v * v - 1.0, flip
        )  # the branch taken is empty; the other has 4 ops x 3 elements
        return (b, y), None

    def run(x, y):
        return jax.lax.scan(body, (x, y), None, length=STEPS)[0]

    x = jnp.linspace(0.0, 1.0, 3 * LANES).reshape(3, LANES)
    return jax.jit(run).lower(x, x + 1.0).compile().as_text()


def test_step_loop_counts_per_run_step() -> None:
    text = _program()
    loops = step_loops(text, STEPS)
    assert len(loops) == 1
    loop = loops[0]
    assert loop["lanes"] == LANES and loop["label"] == "forward"
    ops = loop["by_opcode"]
    # the step's own work, per run: 3 multiplies, 3 adds, 3 tanh; the guard of the rare branch
    # (|flip| < 10 and its "all") is real work as well
    assert ops["multiply"] == 3 and ops["add"] == 3 and ops["tanh"] == 3
    assert loop["transcendental_per_run_step"] == 3
    assert "sine" not in ops  # the costlier branch of a conditional is not counted
    assert not set(ops) & {"concatenate", "slice", "copy", "broadcast"}  # moves are not operations
    assert loop["kernels_per_step"].get("conditional", 0) >= 2
    assert loop["ops_per_run_step"] == sum(ops.values())
    assert step_loops(text, STEPS + 1) == []  # another trip count: no loop


def test_count_ops_walks_nested_fusions() -> None:
    """A fusion's operations count once per element of its instructions' shapes, over the width."""
    text = jax.jit(lambda x: jnp.exp(x * 2.0) + 1.0).lower(jnp.ones((5, 16))).compile().as_text()
    comps = computations(text)
    entry = next(name for name, c in comps.items() if c.startswith("ENTRY"))
    counts = count_ops(comps, entry, 16)
    assert np.isclose(counts["ops_per_run_step"], 15.0)  # 5 x (multiply, exponential, add)
    assert counts["transcendental_per_run_step"] == 5
