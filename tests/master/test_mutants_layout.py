"""Where the values of a run live (master/layout.py), position by position (issue 30, mutation
testing): each kind's array and its held half, which connections read the held copy, the
results' columns (Real, Integer, Boolean and FMI 3.0 types mixed, records in any order), the
start values. On a stand-in for a loaded system (the attributes ValueLayout reads), so every
type and layout can be set without building FMUs."""
from __future__ import annotations

import numpy as np
import pytest

from tests.master.standin_system import Conn, FakeSystem, Inst, Var
from wmr_cosim.master.layout import DTYPE_OF_KIND, KIND_OF_TYPE, ValueLayout, start_value


def _system(sampling="sampled", p_record=None):
    # p: outputs declared out of value-reference order (vr 7, 3, 5, 9 and a Boolean, an Int64)
    p = Inst("p", [Var("y", "Real", 7, "1.5", "m"), Var("n", "Integer", 3, "4"),
                   Var("z", "Real", 5, None, "rad"), Var("ok", "Boolean", 9, "true"),
                   Var("big", "Int64", 11, "9007199254740993"), Var("mode", "Enumeration", 2, "2")],
             record=p_record if p_record is not None else ["y", "z"])
    q = Inst("q", [Var("u", "Real", 0), Var("m", "Integer", 1), Var("b", "Boolean", 2),
                   Var("w", "Real", 3, "-2.0", "N"), Var("v", "Real", 4, "0.25")],
             record=["w"])
    conns = [Conn("p", "y", "q", "u"), Conn("p", "n", "q", "m"), Conn("p", "ok", "q", "b"),
             Conn("q", "v", "p", "z", same_step=True)]
    return FakeSystem([p, q], conns, sampling)


def test_positions_follow_the_instances_then_the_value_references():
    lay = ValueLayout(_system())
    assert lay.names == ["p", "q"]
    # what each instance reads: connected outputs, then its record list (repeats kept here)
    assert lay.needed == {"p": ["y", "n", "ok", "y", "z"], "q": ["v", "w"]}
    assert lay.read_order(_system().instances["p"], "p") == ["n", "z", "y", "ok"]
    assert lay.position == {("p", "n"): ("i", 0), ("p", "z"): ("r", 0), ("p", "y"): ("r", 1),
                            ("p", "ok"): ("b", 0), ("q", "w"): ("r", 2), ("q", "v"): ("r", 3)}
    assert {k: [(n, sv.name) for n, sv in v] for k, v in lay.per_kind.items()} == {
        "r": [("p", "z"), ("p", "y"), ("q", "w"), ("q", "v")], "i": [("p", "n")], "b": [("p", "ok")]}


def test_each_kind_lives_in_one_buffer_of_live_and_held_halves():
    lay = ValueLayout(_system())
    assert {k: (b.dtype, b.size) for k, b in lay.buffer.items()} == {
        "r": (np.float64, 8), "i": (np.int32, 2), "b": (np.int32, 2)}
    # start values, converted per type (a missing start is 0)
    assert lay.values["r"].tolist() == [0.0, 1.5, -2.0, 0.25]
    assert lay.values["i"].tolist() == [4] and lay.values["b"].tolist() == [1]
    assert lay.held["r"].tolist() == [0.0] * 4 and lay.held["i"].tolist() == [0]
    for k, b in lay.buffer.items():   # views into the one buffer: [live | held]
        n = b.size // 2
        assert np.shares_memory(lay.values[k], b) and np.shares_memory(lay.held[k], b)
        lay.values[k][:] = 7
        lay.held[k][:] = 9
        assert b[:n].tolist() == [7] * n and b[n:].tolist() == [9] * n


@pytest.mark.parametrize("sampling, held_kinds", [("sampled", ["b", "i", "r"]), ("newest", [])])
def test_connections_read_at_tk_take_the_held_copy(sampling, held_kinds):
    s = _system(sampling)
    lay = ValueLayout(s)
    assert lay.held_kinds == held_kinds
    y, n, ok, v = s.connections
    off = 1 if sampling == "sampled" else 0
    assert lay.source(y) == ("r", 1 + 4 * off)
    assert lay.source(n) == ("i", 0 + 1 * off) and lay.source(ok) == ("b", 0 + 1 * off)
    assert lay.source(v) == ("r", 3)   # passed within the step: the live value
    lay.values["r"][:] = [1.0, 2.0, 3.0, 4.0]
    lay.values["i"][:] = [5]
    lay.values["b"][:] = [0]
    lay.hold()
    want = {"r": [1.0, 2.0, 3.0, 4.0], "i": [5], "b": [0]} if held_kinds else {"r": [0.0] * 4, "i": [0], "b": [0]}
    assert {k: lay.held[k].tolist() for k in "rib"} == want


def test_only_the_kinds_some_connection_holds_are_copied():
    s = _system(p_record=["ok", "y"])
    s.connections = [c for c in s.connections if c.src_variable != "ok"]   # no Boolean held
    lay = ValueLayout(s)
    assert lay.held_kinds == ["i", "r"]
    assert lay.values["b"].tolist() == [1]   # p.ok starts true
    lay.hold()
    assert lay.held["b"].tolist() == [0] and lay.held["i"].tolist() == [4]
    s.connections = [c for c in s.connections if c.src_variable == "v"]   # only in-step
    assert ValueLayout(s).held_kinds == []


def test_the_columns_in_record_order_with_their_units():
    lay = ValueLayout(_system(p_record=["ok", "y", "n", "z"]))
    assert lay.columns == ["time", "p.ok", "p.y", "p.n", "p.z", "q.w"]
    assert lay.units == ["s", None, "m", None, "rad", "N"]
    assert lay.rec_other == [(1, "b", 0), (3, "i", 0)]
    assert lay.rec_take.tolist() == [1, 0, 2] and lay.rec_cols.tolist() == [2, 4, 5]
    assert lay.rec_take.dtype == np.intp and lay.rec_cols.dtype == np.intp
    assert lay.n_real == 4 and not lay.real_block and not lay.real_identity


@pytest.mark.parametrize("record, block, identity", [
    (["z", "y"], True, False),    # q.v is read (connected) but not recorded
    (["y", "z"], True, False),    # the reals after the time column, out of position order
])
def test_real_columns_as_one_block(record, block, identity):
    lay = ValueLayout(_system(p_record=record))
    assert (lay.real_block, lay.real_identity) == (block, identity)


def test_every_real_recorded_in_position_order_is_one_copy():
    s = _system(p_record=["z", "y"])
    s.instances["q"].record = ["w", "v"]
    lay = ValueLayout(s)
    assert lay.real_block and lay.real_identity
    assert lay.rec_take.tolist() == [0, 1, 2, 3] and lay.rec_cols.tolist() == [1, 2, 3, 4]
    s.instances["q"].record = ["v", "w"]
    lay = ValueLayout(s)
    assert lay.real_block and not lay.real_identity and lay.rec_take.tolist() == [0, 1, 3, 2]


@pytest.mark.parametrize("type_, start, value", [
    ("Real", None, 0), ("Real", "1.5", 1.5), ("Float32", "-2", -2.0), ("Integer", "3", 3),
    ("Enumeration", "2", 2), ("Int8", "-4", -4), ("Boolean", "true", 1), ("Boolean", "True", 1),
    ("Boolean", "1", 1), ("Boolean", "false", 0), ("Boolean", "0", 0), ("Boolean", True, 1),
    ("Int64", "9007199254740993", 9007199254740992.0), ("UInt64", "5", 5.0),
])
def test_start_values_by_type(type_, start, value):
    got = start_value(Var("v", type_, 0, start))
    assert got == value and type(got) is type(value)


def test_kinds_and_dtypes():
    # FMI 3.0's 64-bit integers ride in the float64 array (exact to 2**53)
    assert KIND_OF_TYPE == {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b", "Integer64": "r"}
    assert DTYPE_OF_KIND == {"r": np.float64, "i": np.int32, "b": np.int32}


def test_no_real_column_recorded_still_indexes_with_integers():
    # (an empty list would make a float array, which numpy refuses as an index)
    s = _system(p_record=["n", "ok"])
    s.instances["q"].record = []
    lay = ValueLayout(s)
    assert lay.rec_take.dtype == np.intp and lay.rec_cols.dtype == np.intp
    assert lay.rec_take.size == lay.rec_cols.size == 0
    row = np.zeros(len(lay.columns))
    row[lay.rec_cols] = lay.values["r"][lay.rec_take]   # what a results row does
    assert lay.columns == ["time", "p.n", "p.ok"] and lay.rec_other == [(1, "i", 0), (2, "b", 0)]
