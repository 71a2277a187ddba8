"""The transport interface's pieces, each against the rule it documents (issue 30, mutation
testing of the HIL link): the latency histogram's bins, percentiles and figures, the duration
format, the loopback rule, the key file, the parameter checks' messages and the state and
counters every transport keeps (:mod:`wmr_cosim.components.hil_link`)."""
from __future__ import annotations

import math

import pytest

from wmr_cosim.components import hil_link
from wmr_cosim.components.hil_link import (COUNTERS, HardwareLink, HilParams, LatencyHistogram, format_us,
                                           is_loopback, read_key)

US = 1e-6


def filled(*values) -> LatencyHistogram:
    h = LatencyHistogram()
    for v in values:
        h.add(v)
    return h


# -- LatencyHistogram ----------------------------------------------------------------------------
@pytest.mark.parametrize("v, index", [
    (0.0, 0), (-5 * US, 0), (0.4 * US, 0), (1.0 * US, 1), (1.5 * US, 1), (999.5 * US, 999), (999.9995 * US, 999),
    (1000.0 * US, 1000), (1234.0 * US, 1023), (9999.0 * US, 1899),
    (10000.0 * US, 1900), (15000.0 * US, 1950), (99999.0 * US, 2799),
])
def test_each_duration_is_counted_in_its_bin(v, index):
    h = filled(v)
    assert h.counts[index] == 1 and sum(h.counts) == 1
    assert h.n == 1 and h.n_over == 0 and h.over == []


@pytest.mark.parametrize("v, index", [(0.5 * US, 0), (500.5 * US, 500), (1234.0 * US, 1023), (15000.0 * US, 1950)])
def test_durations_in_one_bin_add_up(v, index):
    h = filled(v, v, v)
    assert h.counts[index] == 3 and sum(h.counts) == 3 and h.n == 3


@pytest.mark.parametrize("v", [0.1, 0.25, 3.0])
def test_durations_from_100_ms_are_kept_exactly(v):
    h = filled(v)
    assert sum(h.counts) == 0 and h.n_over == 1 and h.over == [v] and h.n == 1


@pytest.mark.parametrize("i, edge", [(0, 1 * US), (1, 2 * US), (999, 1000 * US), (1000, 1010 * US),
                                     (1023, 1240 * US), (1899, 10000 * US), (1900, 10100 * US),
                                     (2799, 100000 * US)])
def test_the_upper_edge_of_each_bin(i, edge):
    assert LatencyHistogram._upper_edge(i) == pytest.approx(edge, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("v, edge", [(1.5 * US, 2 * US), (1234.5 * US, 1240 * US), (15050.0 * US, 15100 * US)])
def test_a_percentile_is_the_upper_edge_of_its_bin(v, edge):
    h = filled(v, 0.5)           # a larger maximum, so the edge is not cut to the max
    assert h.percentile(50.0) == pytest.approx(edge, rel=1e-9)
    assert h.percentile(0.0) == pytest.approx(edge, rel=1e-9)   # rank at least 1
    assert h.percentile(100.0) == 0.5


def test_a_percentile_is_at_most_the_maximum():
    h = filled(1.5 * US)
    assert h.percentile(50.0) == 1.5 * US and h.max == 1.5 * US


def test_nearest_rank_percentiles_count_every_bin():
    # ten values 1..10 us (bins 1..10): the q-th percentile is the ceil(q/10)-th value's bin
    h = filled(*[(k + 0.5) * US for k in range(1, 11)], 0.5)   # and one over 100 ms: 11 values
    for q, k in ((9.0, 1), (10.0, 2), (50.0, 6), (90.0, 10), (95.0, 11)):
        rank = math.ceil(q / 100 * 11)
        assert rank == k
        want = 0.5 if k == 11 else (k + 1) * US
        assert h.percentile(q) == pytest.approx(want, rel=1e-9), q


def test_long_durations_are_ranked_exactly_beyond_the_bins():
    h = filled(5 * US, 0.3, 0.1, 0.2)
    assert h.percentile(25.0) == pytest.approx(6 * US)
    assert (h.percentile(50.0), h.percentile(75.0), h.percentile(100.0)) == (0.1, 0.2, 0.3)


def test_only_the_first_long_durations_are_kept_then_counted():
    class Small(LatencyHistogram):
        __slots__ = ()
        OVER_KEEP = 2

    h = Small()
    for v in (0.4, 0.2, 0.3, 0.9):
        h.add(v)
    assert h.over == [0.4, 0.2] and h.n_over == 4 and h.n == 4 and h.max == 0.9
    # ranks beyond what was kept: the maximum
    assert h.percentile(25.0) == 0.2 and h.percentile(50.0) == 0.4 and h.percentile(75.0) == 0.9


def test_count_sum_mean_max_and_figures():
    h = filled(10.5 * US, 30.5 * US, 2e-3, 0.2)
    assert h.n == 4 and h.sum == pytest.approx(0.202041, rel=1e-12) and h.max == 0.2
    assert h.mean == pytest.approx(0.202041 / 4, rel=1e-12)
    f = h.figures()
    assert set(f) == {"p50", "p99", "p99.9", "max", "mean", "n"}
    assert f["p50"] == pytest.approx(31 * US) and f["p99"] == 0.2 and f["p99.9"] == 0.2
    assert (f["max"], f["n"]) == (0.2, 4) and f["mean"] == pytest.approx(h.mean)
    assert filled(-1.0).max == 0.0   # the maximum starts at 0
    empty = LatencyHistogram()
    assert (empty.mean, empty.percentile(50.0), empty.n, empty.sum) == (0.0, 0.0, 0, 0.0)


# -- format_us, is_loopback ------------------------------------------------------------------------
@pytest.mark.parametrize("s, text", [(12e-6, "12 us"), (0.0, "0 us"), (999.4e-6, "999 us"),
                                     (1e-3, "1 ms"), (1.234e-3, "1.23 ms"), (0.25, "250 ms"), (12.5, "1.25e+04 ms")])
def test_durations_are_written_in_us_below_a_millisecond(s, text):
    assert format_us(s) == text


@pytest.mark.parametrize("host, loop", [("localhost", True), ("127.0.0.1", True), ("127.8.9.10", True),
                                        ("::1", True), ("10.0.0.1", False), ("192.168.1.2", False),
                                        ("robot.local", False), ("", False), ("LOCALHOST", False)])
def test_loopback_hosts(host, loop):
    assert is_loopback(host) is loop


# -- read_key --------------------------------------------------------------------------------------
def test_no_key_file_is_no_key():
    assert read_key("", "X.key_file") is None


def test_a_key_is_the_file_stripped_of_surrounding_whitespace(tmp_path):
    p = tmp_path / "k"
    p.write_bytes(b"  \n0123456789abcdef\n\n")
    assert read_key(str(p), "X.key_file") == b"0123456789abcdef"


def test_a_short_key_is_refused_with_its_length_and_how_to_make_one(tmp_path):
    p = tmp_path / "k"
    p.write_bytes(b"0123456789abcde \n")   # 15 bytes once stripped
    with pytest.raises(ValueError) as e:
        read_key(str(p), "Plant.key_file")
    assert str(e.value) == (f"Plant.key_file: the key in {p} has 15 bytes; give at least 16 (e.g. "
                            f"`head -c 32 /dev/urandom | base64 > {p}`)")


def test_a_missing_key_file_is_named(tmp_path):
    p = tmp_path / "none"
    with pytest.raises(ValueError) as e:
        read_key(str(p), "Plant.key_file")
    assert str(e.value) == f"Plant.key_file: cannot read the key file {p} (No such file or directory)"
    assert e.value.__cause__ is None and e.value.__suppress_context__


# -- HilParams -------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, text", [
    (dict(mode="fast"), "HilParams.mode: must be one of lockstep, realtime, got 'fast'"),
    (dict(host="  "), "HilParams.host: must name the hardware endpoint, got an empty string"),
    (dict(transport="tcp"), "HilParams.transport: must be one of udp, ros2, got 'tcp'"),
    (dict(ros_qos="best"), "HilParams.ros_qos: must be one of sensor_data, reliable, got 'best'"),
    (dict(ros_pose_type="tf"), "HilParams.ros_pose_type: must be one of odometry, pose_stamped, got 'tf'"),
    (dict(ros_joints="right"), "HilParams.ros_joints: give the right and the left wheel's joint names, "
                               "comma-separated, got 'right'"),
    (dict(ros_joints="a,b,c"), None), (dict(ros_joints="a, ,"), None),
])
def test_parameter_checks_say_what_is_allowed(kw, text):
    with pytest.raises(ValueError) as e:
        HilParams(**kw)
    if text is not None:
        assert str(e.value) == text
    else:
        assert str(e.value).startswith("HilParams.ros_joints: give the right and the left")


@pytest.mark.parametrize("kw", [dict(mode="realtime"), dict(transport="ros2", ros_qos="reliable",
                                                            ros_pose_type="pose_stamped"),
                                dict(ros_joints=" r , l "), dict(host="robot.local")])
def test_valid_parameters_pass(kw):
    p = HilParams(**kw)
    for k, v in kw.items():
        assert getattr(p, k) == v


# -- HardwareLink: the state every transport keeps -------------------------------------------------
class Bare(HardwareLink):
    def __init__(self, mode="lockstep", initial=(1, 2.5)):
        self._init_link(HilParams(mode=mode), initial)


def test_a_new_link_holds_its_initial_measurement_and_zero_counters():
    link = Bare()
    assert link.measurement == (1.0, 2.5) and all(type(v) is float for v in link.measurement)
    assert link.lockstep is True and Bare("realtime").lockstep is False
    assert link.hw_time == 0.0 and link.counts == {k: 0 for k in COUNTERS}
    assert (link.rtt_last, link.rtt_sum, link.rtt_n, link.rtt_max) == (0.0, 0.0, 0, 0.0)
    assert link.rtt_hist.n == 0 and link.messages == [] and link.lost_reason is None
    assert link.rtt_mean == 0.0 and link.rtt_percentile(50) == 0.0 and link.local_port == 0
    assert link.params == HilParams()


def test_the_interface_methods_are_for_the_transports():
    link = Bare()
    with pytest.raises(NotImplementedError):
        link.where
    for call in (lambda: link.connect(0.0), lambda: link.step(0.0, 1e-3, ()), lambda: link.close()):
        with pytest.raises(NotImplementedError):
            call()


def test_round_trips_are_summed_and_binned():
    link = Bare()
    for rtt in (50.5 * US, 20.5 * US, 2e-3):
        link._add_rtt(rtt)
    assert link.rtt_last == 2e-3 and link.rtt_n == 3 and link.rtt_max == 2e-3
    assert link.rtt_sum == pytest.approx(2.071e-3, rel=1e-12)
    assert link.rtt_mean == pytest.approx(2.071e-3 / 3, rel=1e-12)
    assert link.rtt_hist.n == 3 and link.rtt_percentile(50) == pytest.approx(51 * US)
    link._add_rtt(10 * US)
    assert link.rtt_max == 2e-3 and link.rtt_last == 10 * US


def test_the_summary_lists_every_counter_then_the_round_trips():
    link = Bare()
    assert link.summary() == ", ".join(f"{k} 0" for k in COUNTERS)
    link.counts["replies"], link.counts["bad_auth"] = 3, 2
    for rtt in (40.5e-6, 60.5e-6, 1.5e-3):
        link._add_rtt(rtt)
    counters = ", ".join(f"{k} {link.counts[k]}" for k in COUNTERS)
    assert counters.startswith("replies 3, lost 0") and counters.endswith("bad_auth 2")
    assert link.summary() == (counters + ", round trip p50 61 us, p99 1.5 ms, max 1.5 ms, mean 534 us")


def test_messages_are_taken_once():
    link = Bare()
    link.messages.append(("info", "a"))
    link.messages.append(("warning", "b"))
    assert link.take_messages() == [("info", "a"), ("warning", "b")]
    assert link.take_messages() == [] and link.messages == []


def test_the_state_round_trips_what_can_be_restored():
    link = Bare()
    link.measurement, link.hw_time = (3.0, 4.0), 1.25
    link.counts["stale"] = 7
    s = link.get_state()
    assert s == {"measurement": [3.0, 4.0], "hw_time": 1.25, "counts": {**{k: 0 for k in COUNTERS}, "stale": 7}}
    link.counts["stale"] = 9
    assert s["counts"]["stale"] == 7   # a copy, not the live counters
    other = Bare()
    other.counts["lost"] = 5
    other.set_state({"measurement": [1, 2], "hw_time": 2, "counts": {"stale": "7"}})
    assert other.measurement == (1.0, 2.0) and all(type(v) is float for v in other.measurement)
    assert other.hw_time == 2.0 and type(other.hw_time) is float
    assert other.counts["stale"] == 7 and type(other.counts["stale"]) is int
    assert other.counts["lost"] == 5   # a counter the state does not name is kept
    other.set_state(s)
    assert other.get_state() == s


def test_the_module_names_what_it_exports():
    assert hil_link.COUNTERS == tuple(hil_link.COUNTER_DESCRIPTIONS)


def test_the_summary_gives_the_median_and_the_99th_percentile():
    link = Bare()
    for k in range(100):
        link._add_rtt((k + 0.5) * US)        # bins 0..99
    link._add_rtt(1.5e-3)
    # 101 round trips: the median is the 51st (51 us), the 99th percentile the 100th (100 us)
    assert link.summary().endswith(", round trip p50 51 us, p99 100 us, max 1.5 ms, mean 64 us")
    two = Bare()
    two._add_rtt(10.5 * US)
    two._add_rtt(20.5 * US)
    # two: the median is the first (its bin's edge 11 us), the 99th percentile the second (the max)
    assert two.summary().endswith(f", round trip p50 11 us, p99 {format_us(20.5 * US)}, max {format_us(20.5 * US)}, "
                                  f"mean {format_us(15.5 * US)}")


def test_the_figures_percentiles_are_the_99th_and_the_999th():
    values = [(k + 0.5) * US for k in range(1499)] + [0.5]      # 1500 values, the largest 0.5 s
    h = filled(*values)
    f = h.figures()
    for key, q in (("p50", 50.0), ("p99", 99.0), ("p99.9", 99.9)):
        v = values[math.ceil(q / 100 * 1500) - 1]                  # the nearest-rank value
        width = 1 * US if v < 1e-3 else 10 * US
        assert v < f[key] <= v + width + 1e-12, key
    assert f["p99"] < f["p99.9"] < f["max"] == 0.5 and f["n"] == 1500


def test_a_duration_just_under_a_millisecond_stays_in_us():
    assert format_us(999.9995e-6) == "1000 us" and format_us(1000.0005e-6) == "1 ms"
