"""Golden vector files of the step: params, initial state and, per step, the inputs and
the output and state words after it (format: ``firmware_ref/replay.c``), with the Python
replay that the C replay must equal."""

from __future__ import annotations

from dataclasses import dataclass, field

from controller.fixed.step import (
    FcInput,
    FcOutput,
    FcParams,
    FcState,
    fc_step,
    flatten,
    unflatten,
    word_count,
)


@dataclass
class Vectors:
    """A vector file: params, initial state, per step the inputs and (golden) the output
    and state words after the step."""

    params: FcParams
    state: FcState
    inputs: list[FcInput] = field(default_factory=list)
    outputs: list[FcOutput] = field(default_factory=list)
    states: list[FcState] = field(default_factory=list)
    comments: list[str] = field(default_factory=list)


def _csv(tag: str, words: list[int]) -> str:
    return ",".join([tag, *map(str, words)])


def format_vectors(v: Vectors) -> str:
    """Text of a vector file (comments first); what replay prints, minus the comments."""
    lines = [f"# {c}" for c in v.comments]
    lines += [_csv("params", flatten(v.params)), _csv("state", flatten(v.state))]
    for k, inp in enumerate(v.inputs):
        words = flatten(inp)
        if v.outputs:
            words += flatten(v.outputs[k]) + flatten(v.states[k])
        lines.append(_csv("step", words))
    return "\n".join(lines) + "\n"


def parse_vectors(text: str) -> Vectors:
    """Inverse of `format_vectors` (outputs/states only if every step row has them)."""
    n_in, n_out, n_st = word_count(FcInput), word_count(FcOutput), word_count(FcState)
    params: FcParams | None = None
    state: FcState | None = None
    inputs: list[FcInput] = []
    outputs: list[FcOutput] = []
    states: list[FcState] = []
    comments: list[str] = []
    for line in text.splitlines():
        if not line.strip():
            continue
        if line.startswith("#"):
            comments.append(line[1:].strip())
            continue
        tag, _, rest = line.partition(",")
        words = [int(w) for w in rest.split(",")]
        if tag == "params":
            params = unflatten(FcParams, words)
        elif tag == "state":
            state = unflatten(FcState, words)
        elif tag == "step":
            inputs.append(unflatten(FcInput, words[:n_in]))
            if len(words) == n_in + n_out + n_st:
                outputs.append(unflatten(FcOutput, words[n_in:n_in + n_out]))
                states.append(unflatten(FcState, words[n_in + n_out:]))
        else:
            raise ValueError(f"unknown record tag {tag!r}")
    if params is None or state is None:
        raise ValueError("vector file needs a params and a state record")
    if outputs and len(outputs) != len(inputs):
        raise ValueError("some step rows lack outputs")
    return Vectors(params, state, inputs, outputs, states, comments)


def replay_python(v: Vectors) -> Vectors:
    """Run the Python model over a vector file's inputs (a new Vectors with the results)."""
    st = v.state
    out = Vectors(v.params, v.state, list(v.inputs), comments=list(v.comments))
    for inp in v.inputs:
        st, o = fc_step(v.params, st, inp)
        out.outputs.append(o)
        out.states.append(st)
    return out
