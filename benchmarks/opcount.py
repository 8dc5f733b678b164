"""Operations per run-step in the compiled step loops: the forward engine against the reverse-mode gradient.

    python -m benchmarks.opcount [--steps 2025] [--batch 256] [--headline-batch 4096] [--json FILE]

Nothing is timed: the optimised HLO of each compiled program (``compiled.as_text()``, after
XLA's fusion, as it runs) is read, and every elementwise operation in the body of each step
loop is counted once per array element, divided by the loop's width in runs (the innermost,
batch axis of its carry), so a figure is *operations per run-step*; a reduction counts its
operand's elements. Fusions, calls and conditionals are walked into; data movement (copies,
slices, pads, concatenations, broadcasts, reshapes, gathers, bit casts) and scalar results
(the step counter, a conditional's index, a guard reduced to one value) are not counted as
operations. Every other instruction at the top of a step's body is a kernel the step
launches (fusions, conditionals, copies, ...), listed apart. Of each ``conditional`` the
branch its step takes on the common path is counted, known by the function that made it
(:data:`BRANCH_TAKEN`, read from the HLO's stack-frame tables): the identity of a stored value
(:func:`auvjax.layout.materialize`; ``x + 0`` only after a NaN), the metrics' update (skipped
only once every run has diverged), a metric window's update skipped (the counts are those of
a step outside the windows; a window that covers every step has no conditional and is
counted: the 5 s transient window, at the horizons here), and the shifted RK4 (not the direct
fallback of a run turning faster than :data:`auvjax.trig.SHIFT_LIMIT` allows). A conditional
from any other function is an error, and so is a step loop holding work this count does not
cover (a ``dot``, a ``custom-call``, ...): never a smaller figure.

Programs, all on the paper scenario with state-feedback PNDSC (the benchmarks' defaults):

- ``forward-f32``: :data:`auvjax.engine.run_batch` in float32 at ``--headline-batch`` runs and
  500 steps (the speed headline's configuration);
- ``forward-f64`` and ``gradient-f64``: the forward engine and the tuning cost's reverse-mode
  ``value_and_grad`` (:func:`auvjax.tune.objective.compile_value_and_grad`, six fleet gains,
  nested checkpointing) on the same ``--batch`` runs, float64, ``--steps`` steps; the gradient
  has three step loops per checkpointed chunk: the value pass, the chunk's recomputation
  (``rematted_computation``) and the backward pass. ``--steps`` should be a square, so that
  every chunk has the same length and no remainder loops are counted apart.

Two bounds follow from the counts, stated as such:

- the gradient's speed over the forward engine's cannot exceed ``forward ops / gradient ops``
  per run-step unless the gradient's kernels run more operations per second than the forward
  engine's do;
- a forward speed of ``R`` run-steps/s needs ``R x ops`` lane-operations per second; printed as
  a share of the nominal ``cores x clock x 2 vector ALU ports x lanes`` (AVX-512: 16 float32
  lanes; the clock is /proc/cpuinfo's, which turbo and AVX-512 clock limits move either way,
  and a VM's cores are assumed to be physical cores). A fused multiply-add is one issue slot
  for two operations, so the share can be met with fewer slots than it says where XLA
  contracts multiplies and adds; transcendental operations (``tanh``, ``log``) count once here
  but take tens of slots each.
"""

from __future__ import annotations

import argparse
import collections
import math
import re
import sys

#: HLO opcodes that move or reshape data rather than compute (not counted as operations).
MOVES = frozenset(
    {
        "parameter",
        "constant",
        "get-tuple-element",
        "tuple",
        "bitcast",
        "broadcast",
        "reshape",
        "iota",
        "reverse",
        "copy",
        "slice",
        "dynamic-slice",
        "dynamic-update-slice",
        "concatenate",
        "pad",
        "transpose",
        "gather",
        "bitcast-convert",
        "after-all",
        "partition-id",
        "replica-id",
    }
)
#: Top-level instructions that are not steps of their own (a kernel is every other one).
_NOT_KERNELS = frozenset({"parameter", "constant", "get-tuple-element", "tuple", "bitcast"})
#: Opcodes that are not elementwise and not counted here: found in a step loop, an error.
_UNCOUNTED = frozenset({"dot", "convolution", "custom-call", "while", "sort", "scatter", "fft", "triangular-solve"})
#: Opcodes counted apart as transcendental (each is a polynomial of tens of instructions).
TRANSCENDENTAL = frozenset(
    {
        "tanh",
        "exponential",
        "exponential-minus-one",
        "log",
        "log-plus-one",
        "logistic",
        "sqrt",
        "rsqrt",
        "cbrt",
        "sine",
        "cosine",
        "tan",
        "atan2",
        "erf",
        "power",
    }
)
_BITWISE = frozenset({"shift-left", "shift-right-logical", "shift-right-arithmetic", "xor", "or", "and", "not"})
HEADLINE = 1.2e7  # run-steps/s: the speed headline of docs/performance.md (state feedback, float32, B = 4096, 2 cores)
GRADIENT_TARGET = 0.25  # the gradient speed target: gradient run-steps/s over forward run-steps/s

_COMPUTATION = re.compile(r"\n(?=(?:ENTRY )?%[\w.\-]+ \()")
_NAME = re.compile(r"(?:ENTRY )?(%[\w.\-]+) \(")
_INSTRUCTION = re.compile(r"\s*(?:ROOT )?(%[\w.\-]+) = (\(?[\w\[\]{},:/*=\s.\-]*?\)?)\s?([a-z][\w\-]*)\((.*)")
_WHILE = re.compile(r"%[\w.\-]+ = \((.*?)\) while\(.*?body=(%[\w.\-]+)(.*)")
_TRIP = re.compile(r'"known_trip_count":\{"n":"(\d+)"\}')
_OP_NAME = re.compile(r'op_name="([^"]*)"')
_ARRAY = re.compile(r"\b([a-z]+\d*)\[([\d,]*)\]")
_SCALAR = re.compile(r"^[a-z]+\d*\[\]")


#: The branch each conditional of a step takes on the common path, by the function that made
#: it (the innermost frame of its source location in the HLO's stack-frame tables):
#: ``"cheapest"`` or ``"costliest"`` by the operations of its branches.
BRANCH_TAKEN = {
    "materialize": "cheapest",  # auvjax.layout: the identity (``x + 0`` only after a NaN)
    "update_metrics": "costliest",  # the metrics' update, skipped only once every run has diverged
    "_gated": "cheapest",  # a metric window's update, skipped outside its window
    "_rk4_shifted": "cheapest",  # the shifted RK4; the direct one only for a run turning too fast
}


def computations(text: str) -> dict[str, str]:
    """The HLO module's computations by name (``%name``), each its whole text."""
    out = {}
    for part in _COMPUTATION.split(text):
        m = _NAME.match(part)
        if m:
            out[m.group(1)] = part
    return out


def _table(text: str, name: str) -> list[str]:
    start = text.find(f"\n{name}\n")
    if start < 0:
        return []
    end = text.find("\n\n", start + 1)
    return text[start + len(name) + 2 : end if end >= 0 else None].split("\n")


def frame_functions(text: str) -> dict[int, str]:
    """``stack_frame_id -> function name`` of each frame's own location (the innermost call)."""
    names = {}
    for line in _table(text, "FunctionNames"):
        m = re.match(r'(\d+) "(.*)"$', line.strip())
        if m:
            names[int(m.group(1))] = m.group(2)
    locations = {}
    for line in _table(text, "FileLocations"):
        m = re.match(r"(\d+) \{file_name_id=\d+ function_name_id=(\d+)", line.strip())
        if m:
            locations[int(m.group(1))] = names.get(int(m.group(2)), "?")
    frames = {}
    for line in _table(text, "StackFrames"):
        m = re.match(r"(\d+) \{file_location_id=(\d+)", line.strip())
        if m:
            frames[int(m.group(1))] = locations.get(int(m.group(2)), "?")
    return frames


def _elements(shape: str) -> int:
    m = _ARRAY.search(shape)
    if m is None or not m.group(2):
        return 1
    return math.prod(int(d) for d in m.group(2).split(","))


def _lanes(carry: str) -> int:
    """The loop's width in runs: the most common innermost dimension (> 1) of its carry's arrays."""
    dims = collections.Counter(
        int(d.split(",")[-1]) for _, d in _ARRAY.findall(carry) if d and int(d.split(",")[-1]) > 1
    )
    return dims.most_common(1)[0][0] if dims else 1


def count_ops(
    comps: dict[str, str], body: str, lanes: int, frames: dict[int, str] | None = None, rules: dict | None = None
) -> dict:
    """Operations per run-step of the loop body ``body`` (see the module docstring) and its kernels.

    ``frames`` (:func:`frame_functions`) and ``rules`` (:data:`BRANCH_TAKEN` by default) pick the
    branch of each conditional; a conditional from a function without a rule is an error.
    """
    frames, rules = frames or {}, BRANCH_TAKEN if rules is None else rules
    ops: collections.Counter = collections.Counter()
    kernels: collections.Counter = collections.Counter()

    def walk(name: str, top: bool, ops: collections.Counter, kernels: collections.Counter) -> None:
        shapes: dict[str, str] = {}
        for line in comps[name].split("\n")[1:]:
            m = _INSTRUCTION.match(line)
            if m is None:
                continue
            result, shape, opcode, rest = m.groups()
            shapes[result] = shape
            if top and opcode not in _NOT_KERNELS:
                kernels[opcode] += 1
            if opcode in ("fusion", "call"):
                walk(re.search(r"(?:calls|to_apply)=(%[\w.\-]+)", rest).group(1), False, ops, kernels)
            elif opcode == "conditional":  # the branch BRANCH_TAKEN names (ties: fewer kernels first)
                listed = re.search(r"branch_computations=\{([^}]*)\}", rest)
                names = (
                    listed.group(1).split(", ")
                    if listed
                    else [re.search(rf"{side}_computation=(%[\w.\-]+)", rest).group(1) for side in ("false", "true")]
                )
                branches = []
                for branch in names:
                    counts = (collections.Counter(), collections.Counter())
                    walk(branch, top, *counts)
                    branches.append(counts)
                frame = re.search(r"stack_frame_id=(\d+)", rest)
                function = frames.get(int(frame.group(1))) if frame else None
                if function not in rules:
                    raise ValueError(
                        f"a conditional made by {function or 'an unknown function'} in {name}: "
                        "say which branch its step takes (benchmarks.opcount.BRANCH_TAKEN)"
                    )
                pick = min if rules[function] == "cheapest" else max
                taken = pick(branches, key=lambda c: (sum(c[0].values()), sum(c[1].values())))
                ops.update(taken[0])
                kernels.update(taken[1])
            elif opcode in _UNCOUNTED:
                raise ValueError(f"{opcode} in a step loop ({name}): this count covers elementwise work only")
            elif opcode in MOVES or _SCALAR.match(shape):  # moves; scalars: the counter, an index, a guard
                continue
            elif opcode in ("reduce", "reduce-window"):  # the operand's elements, each combined once
                operand = re.match(r"\s*(%[\w.\-]+)", rest).group(1)
                ops[opcode] += _elements(shapes.get(operand, shape)) / lanes
            else:
                ops[opcode] += _elements(shape) / lanes

    walk(body, True, ops, kernels)
    return {
        "ops_per_run_step": sum(ops.values()),
        "transcendental_per_run_step": sum(v for k, v in ops.items() if k in TRANSCENDENTAL),
        "bitwise_per_run_step": sum(v for k, v in ops.items() if k in _BITWISE),
        "by_opcode": dict(ops.most_common()),
        "kernels_per_step": dict(kernels),
    }


def step_loops(text: str, trip: int, rules: dict | None = None) -> list[dict]:
    """The loops of ``trip`` iterations whose body holds no loop (a step loop), counted
    (``rules``: :data:`BRANCH_TAKEN` and more, for programs of other functions)."""
    comps, frames = computations(text), frame_functions(text)
    loops = []
    for line in text.split("\n"):
        m = _WHILE.search(line)
        if m is None:
            continue
        n = _TRIP.search(m.group(3))
        body = m.group(2)
        if n is None or int(n.group(1)) != trip or " while(" in comps[body]:
            continue
        op_name = _OP_NAME.search(m.group(3))
        op_name = op_name.group(1) if op_name else ""
        label = (
            "recomputation"
            if "rematted_computation" in op_name
            else "backward"
            if "transpose(" in op_name
            else "forward"
        )
        lanes = _lanes(m.group(1))
        loops.append(
            {"label": label, "trip": trip, "lanes": lanes, "body": body} | count_ops(comps, body, lanes, frames, rules)
        )
    return loops


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.opcount", description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=2025, help="steps of the float64 programs (a square: 2025 = 45^2)")
    p.add_argument("--batch", type=int, default=256, help="runs of the float64 forward and gradient programs")
    p.add_argument("--headline-batch", type=int, default=4096, help="runs of the float32 forward program")
    p.add_argument("--devices", type=int, default=None, help="CPU host devices (default: one per core)")
    p.add_argument("--json", metavar="FILE", help="write the counts as JSON here")
    args = p.parse_args(argv)
    chunk = round(math.sqrt(args.steps))
    if chunk * chunk != args.steps:
        p.error(f"--steps must be a square (every checkpointed chunk the same length), got {args.steps}")

    from .throughput import Bench, GradBench, _fp32_peak, _machine, host_devices, write_results

    devices = host_devices(args.devices)
    import jax

    from auvjax.engine import run_batch
    from auvjax.tune.objective import compile_value_and_grad

    machine = _machine(jax)
    result = {"machine": machine, "settings": vars(args) | {"devices": devices}, "programs": {}}

    def forward(x64: bool, batch: int, steps: int) -> list[dict]:
        jax.config.update("jax_enable_x64", x64)
        bench = Bench("state", x64, (), steps, 0.2)
        params, in_axes, keys = bench.inputs(batch)
        return step_loops(run_batch.lower(bench.cfg, params, in_axes, keys).compile().as_text(), steps)

    headline_steps = 500
    result["programs"]["forward-f32"] = forward(False, args.headline_batch, headline_steps)
    result["programs"]["forward-f64"] = forward(True, args.batch, args.steps)
    grad = GradBench("state", True, (), "reverse", args.steps, 0.2)
    cfg, spec, tchunk, call_args = grad.grad_inputs(args.batch)
    compiled = compile_value_and_grad(*call_args, cfg=cfg, spec=spec, chunk=tchunk, mode="reverse")
    result["programs"]["gradient-f64"] = step_loops(compiled.as_text(), tchunk)
    for name, loops in result["programs"].items():
        if not loops:
            raise SystemExit(
                f"error: no step loop found in the {name} program (has the engine's loop structure changed?)"
            )

    print(
        f"# {machine['device_count']} x {machine['device_kind']}, jax {machine['jax']}, {machine.get('cpu_model', '')}"
    )
    print(
        f"{'program':14s} {'loop':14s} {'runs':>5s} {'ops/run-step':>12s} {'transc.':>8s} {'bitwise':>8s}  kernels per step"
    )
    for name, loops in result["programs"].items():
        for loop in loops:
            print(
                f"{name:14s} {loop['label']:14s} {loop['lanes']:5d} {loop['ops_per_run_step']:12.0f} "
                f"{loop['transcendental_per_run_step']:8.0f} {loop['bitwise_per_run_step']:8.0f}  {loop['kernels_per_step']}"
            )

    total = {name: sum(loop["ops_per_run_step"] for loop in loops) for name, loops in result["programs"].items()}
    ratio = total["gradient-f64"] / total["forward-f64"]
    bounds = {
        "gradient_ops_over_forward_ops": ratio,
        "gradient_speed_bound": 1.0 / ratio,
        "gradient_target": GRADIENT_TARGET,
    }
    print(
        f"\ngradient: {total['gradient-f64']:.0f} ops per run-step against the forward engine's "
        f"{total['forward-f64']:.0f} ({ratio:.2f}x): at the forward engine's operations per second the "
        f"gradient runs at most {1.0 / ratio:.3f}x its speed (target {GRADIENT_TARGET}x)"
    )
    peak = _fp32_peak(machine)
    if peak is not None and machine["platform"] == "cpu":
        slots = peak["gflops"] * 1e9 / 2  # lane-issue slots per second: the peak counts an FMA as 2 flops
        need = HEADLINE * total["forward-f32"]
        bounds |= {"headline": HEADLINE, "headline_lane_ops_per_s": need, "headline_share_of_issue_slots": need / slots}
        print(
            f"headline: {HEADLINE:.2g} run-steps/s x {total['forward-f32']:.0f} ops = {need:.3g} lane-ops/s = "
            f"{100 * need / slots:.0f} % of the nominal {slots:.3g} vector issue slots per second "
            f"({peak['how'].split(' = ')[0].replace(' x 2 flop/FMA', '')}, one op per lane per slot)"
        )
    result["bounds"] = bounds
    if args.json:
        print(f"wrote {write_results(args.json, result)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
