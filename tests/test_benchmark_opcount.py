"""``benchmarks/opcount.py`` counts what a step loop computes, per run-step, from the compiled HLO.

Its figures back the speed and gradient bounds in docs/performance.md: here it reads small compiled
loops whose work is known, so a miscounted loop width, a costlier branch counted, a branch
counted twice, a missed fusion, a data move or the loop's bookkeeping counted as an
operation, a wrong kernel count, an outer loop taken for a step loop or a gradient's loops
mislabelled all fail.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import REPO_ROOT

from auvjax.layout import materialize

sys.path.insert(0, str(REPO_ROOT))
from benchmarks.opcount import BRANCH_TAKEN, computations, count_ops, step_loops

LANES, STEPS = 48, 7
#: The test step's own conditional takes its cheap branch (a rare fallback, as the RK4's).
RULES = BRANCH_TAKEN | {"_step": "cheapest"}


def _step(carry, _):
    """Per run: 3 x (multiply, add), 3 tanh, 3 multiplies in the common branch of a rare fallback
    (whose other branch does 5 operations x 3 elements), one stored value (``materialize``) and
    a data move."""
    x, y = carry
    a = materialize(x * 0.5 + y)
    b = jnp.tanh(a)
    flip = jnp.concatenate([b[1:], b[:1]])  # a move, not an operation
    y = jax.lax.cond(jnp.all(jnp.abs(flip) < 10.0), lambda v: v * 3.0, lambda v: jnp.sin(v) * 2.0 + v * v - 1.0, flip)
    return (b, y), None


def _inputs():
    x = jnp.linspace(0.0, 1.0, 3 * LANES).reshape(3, LANES)
    return x, x + 1.0


def _loop_text() -> str:
    run = jax.jit(lambda x, y: jax.lax.scan(_step, (x, y), None, length=STEPS)[0])
    return run.lower(*_inputs()).compile().as_text()


def test_step_loop_counts_per_run_step() -> None:
    text = _loop_text()
    loops = step_loops(text, STEPS, RULES)
    assert len(loops) == 1
    loop = loops[0]
    assert loop["lanes"] == LANES and loop["label"] == "forward"
    ops = loop["by_opcode"]
    # 3 multiplies of the step, 3 of the branch taken (once: a branch counted twice gives 9)
    assert ops["multiply"] == 6 and ops["add"] == 3 and ops["tanh"] == 3
    assert loop["transcendental_per_run_step"] == 3
    assert "sine" not in ops and "subtract" not in ops  # the costlier branch is not counted
    assert not set(ops) & {"concatenate", "slice", "copy", "broadcast"}  # moves are not operations
    assert loop["kernels_per_step"]["conditional"] == 2  # materialize's and the fallback's
    assert step_loops(text, STEPS + 1, RULES) == []  # another trip count: no loop


def test_each_conditional_takes_the_branch_its_function_is_known_to_take() -> None:
    """The branch comes from the function that made the conditional (the HLO's stack frames):
    the other branch when the rule says so, and an error for a function without a rule."""
    text = _loop_text()
    ops = step_loops(text, STEPS, BRANCH_TAKEN | {"_step": "costliest"})[0]["by_opcode"]
    assert ops["sine"] == 3 and ops["multiply"] == 3 + 6  # the step's 3, the fallback's 2 x 3
    with pytest.raises(ValueError, match="_step"):
        step_loops(text, STEPS)


def test_outer_loops_are_not_step_loops() -> None:
    """A loop whose body holds a loop (the engine's chunks, a checkpoint's blocks) is not counted."""

    def run(x, y):
        def block(c, _):
            return jax.lax.scan(_step, c, None, length=STEPS)[0], None

        return jax.lax.scan(block, (x, y), None, length=STEPS)[0]

    loops = step_loops(jax.jit(run).lower(*_inputs()).compile().as_text(), STEPS, RULES)
    assert len(loops) == 1 and loops[0]["by_opcode"]["multiply"] == 6


def test_a_checkpointed_gradient_has_three_labelled_loops() -> None:
    """Value pass, the block's recomputation and the backward pass, as the engine's gradient has."""

    def step(x, _):
        return jnp.tanh(x * 1.5 + 0.1), None

    def loss(x):
        block = jax.checkpoint(lambda c, _: (jax.lax.scan(step, c, None, length=STEPS)[0], None))
        return jnp.sum(jax.lax.scan(block, x, None, length=3)[0])

    text = jax.jit(jax.grad(loss)).lower(jnp.ones((3, LANES))).compile().as_text()
    labels = sorted(loop["label"] for loop in step_loops(text, STEPS))
    assert labels == ["backward", "forward", "recomputation"]


def test_count_ops_walks_fusions() -> None:
    """A fusion's operations count once per element of its instructions' shapes, over the width;
    a reduction counts its operand's elements."""
    text = jax.jit(lambda x: jnp.exp(x * 2.0) + 1.0).lower(jnp.ones((5, 16))).compile().as_text()
    comps = computations(text)
    entry = next(name for name, c in comps.items() if c.startswith("ENTRY"))
    counts = count_ops(comps, entry, 16)
    assert np.isclose(counts["ops_per_run_step"], 15.0)  # 5 x (multiply, exponential, add)
    assert counts["transcendental_per_run_step"] == 5
    text = jax.jit(lambda x: jnp.sum(x * x, axis=0)).lower(jnp.ones((5, 16))).compile().as_text()
    comps = computations(text)
    entry = next(name for name, c in comps.items() if c.startswith("ENTRY"))
    ops = count_ops(comps, entry, 16)["by_opcode"]
    assert np.isclose(sum(ops.values()), 10.0)  # 5 multiplies and 5 elements reduced, per lane
