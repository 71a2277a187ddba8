"""FMU state save/restore for every block kind (the slave classes, without building): restoring
a state and repeating a step gives the outputs of a twin that never left that state, whatever
inputs and steps came in between, through the state object and through its bytes.

RemotePlant is left out: its state is the link's (tests/hil)."""
from __future__ import annotations

import importlib

import pytest
from hypothesis import given, settings, strategies as st
from pythonfmu.enums import Fmi2Causality, Fmi2Status

from wmr_cosim.fmus.build import REGISTRY

KINDS = sorted(n for n in REGISTRY if n != "RemotePlant")
H = 1e-3


def _slave(name: str):
    cls = getattr(importlib.import_module(f"wmr_cosim.fmus.{REGISTRY[name]}"), name)
    s = cls(instance_name="state")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


def _vrs(s, causality):
    return [v.value_reference for v in s.vars.values() if v.causality == causality]


def _outputs(s) -> list[float]:
    return list(s.get_real(_vrs(s, Fmi2Causality.output)))


def _errors(s) -> list[str]:
    return [m.msg for m in s.log_queue if m.status == Fmi2Status.error]


def _step(s, k: int, inputs: list[float] | None) -> None:
    """Set the inputs (None: keep those the block has) and step from t_k."""
    ins = _vrs(s, Fmi2Causality.input)
    if ins and inputs is not None:
        s.set_real(ins, inputs[:len(ins)])
    assert s.do_step(k * H, H), _errors(s)


#: Input vectors (the longest block has 27 inputs; each takes its first ones): values of the size
#: the closed loop sees (poses, speeds, torques). The offset per input keeps a drawn vector of
#: equal values (Hypothesis likes those) from cancelling, e.g. the plant's tau_r - tau_d_r.
vectors = st.lists(st.floats(-2.0, 2.0, allow_nan=False), min_size=27, max_size=27).map(
    lambda vs: [round(v, 6) + 0.37 * i - 1.0 for i, v in enumerate(vs)])


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(KINDS), warm=st.lists(vectors, min_size=1, max_size=4),
       between=st.lists(vectors, min_size=1, max_size=3), again=st.none() | vectors,
       via_bytes=st.booleans())
def test_a_restored_state_repeats_the_step_of_a_twin_that_never_left_it(kind, warm, between, again, via_bytes):
    # again None: the host steps on without setting inputs, so the restored inputs are used.
    s, twin = _slave(kind), _slave(kind)
    for k, u in enumerate(warm):
        _step(s, k, u)
        _step(twin, k, u)
    k0 = len(warm)
    state = s._get_fmu_state()
    saved = _outputs(s)
    if via_bytes:
        state = type(s)._fmu_state_from_bytes(type(s)._fmu_state_to_bytes(state))
    for j, u in enumerate(between):            # wander off: other inputs, other steps
        _step(s, k0 + j, u)
    s._set_fmu_state(state)
    assert _outputs(s) == saved, "the restored outputs are those of the saved state"
    _step(s, k0, again)
    _step(twin, k0, again)
    assert _outputs(s) == _outputs(twin)
    _step(s, k0 + 1, again)
    _step(twin, k0 + 1, again)
    assert _outputs(s) == _outputs(twin), "and the step after it too (hidden state restored)"
    assert not _errors(s)


@pytest.mark.parametrize("kind", KINDS)
def test_inputs_set_after_a_restore_and_before_the_step_are_the_ones_used(kind):
    # A host that restores a state, sets inputs, changes its mind and sets others before it
    # steps: only the last inputs count (the restored state's inputs are overwritten, not mixed).
    s, twin = _slave(kind), _slave(kind)
    first, junk, used = [0.3] * 27, [1.7] * 27, [-0.6 + 0.01 * i for i in range(27)]
    _step(s, 0, first)
    _step(twin, 0, first)
    state = s._get_fmu_state()
    _step(s, 1, junk)
    s._set_fmu_state(state)
    ins = _vrs(s, Fmi2Causality.input)
    if ins:
        s.set_real(ins, junk[:len(ins)])
    _step(s, 1, used)
    _step(twin, 1, used)
    assert _outputs(s) == _outputs(twin)
