"""Fuzzy IN estimator: the behaviour mutation testing found unchecked (docs/mutation.md).

test_fuzzy.py compares the fast path with scikit-fuzzy at the default parameters. Here the
min-max-centroid algorithm is checked against a brute-force evaluation written from the rule
base's definition (five even triangles with shoulders, rule k -> IN_R set k and IN_L set 4 - k,
min implication, max aggregation) and scikit-fuzzy's discretisation (the aggregate taken at the
output universe's points and the sets' cut points, linear in between; its centroid here by fine
sampling, not by the trapezoid formula), for other bands and universes too; and against closed
forms where one rule fires alone.
"""
import numpy as np
import pytest

from wmr_cosim.components.fuzzy import FuzzyInertia, FuzzyInertiaParams, evaluate_exact, trimf

FINE = 200_001   # sampling of the aggregate: the centroid's error is of order (1 / FINE)^2


def _tri(u, lo, c, hi):
    """A triangle (or a shoulder when lo == c or c == hi) on a fine grid, by its definition."""
    up = np.where(u <= c, (u - lo) / (c - lo) if c > lo else 1.0, 0.0)
    down = np.where(u >= c, (hi - u) / (hi - c) if hi > c else 1.0, 0.0)
    return np.clip(np.maximum(np.where(u <= c, up, 0.0), np.where(u >= c, down, 0.0)), 0.0, 1.0)


def _sets(lo, hi):
    c = np.linspace(lo, hi, 5)
    w = c[1] - c[0]
    return [(max(lo, ck - w), ck, min(hi, ck + w)) for ck in c]


def _integral(f, x):
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))


def _brute_force(p, s):
    """(IN_R, IN_L) for fuzzy input s (see the module docstring)."""
    s = min(1.0, max(-1.0, s))
    firing = [float(_tri(np.array([s]), *abc)[0]) for abc in _sets(-1.0, 1.0)]
    universe = np.linspace(p.IN_min, p.IN_max, p.output_points)
    sets = _sets(p.IN_min, p.IN_max)
    fine = np.linspace(p.IN_min, p.IN_max, FINE)
    res = []
    for order in (range(5), range(4, -1, -1)):
        levels = [(f, sets[k]) for f, k in zip(firing, order)]
        cuts = [v for f, (lo, c, hi) in levels for v in (lo + f * (c - lo), hi - f * (hi - c))]
        pts = np.unique(np.concatenate([universe, cuts]))
        agg = np.max([np.minimum(f, _tri(pts, *abc)) for f, abc in levels], axis=0)
        on_fine = np.interp(fine, pts, agg)
        res.append(_integral(on_fine * fine, fine) / _integral(on_fine, fine))
    return res


INPUTS = [-1.0, -0.83, -0.5, -0.31, -0.07, 0.0, 0.12, 0.25, 0.4, 0.66, 0.97, 1.0]


# Parameters are built in the test, not at collection: mutmut forks a mutant's run from a process
# that already imported this module, so objects made at import would be the unmutated ones.
@pytest.mark.parametrize("kw", [
    {},
    dict(IN_min=0.2, IN_max=0.9, input_points=5, output_points=9),   # coarsest universes
    dict(IN_min=0.05, IN_max=0.3, input_points=41, output_points=17),
], ids=["default", "coarse", "other-band"])
def test_the_algorithm_equals_a_brute_force_mamdani_evaluation(kw):
    p = FuzzyInertiaParams(**kw)
    got = evaluate_exact(p, INPUTS)
    want = np.array([_brute_force(p, s) for s in INPUTS])
    # tolerance: the fine sampling's quadrature error (~1e-11 here), far below what a change of
    # a set, a cut or the centroid formula moves (1e-5 and more)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_closed_forms_where_one_rule_fires_fully():
    p = FuzzyInertiaParams()   # band 0.12-0.36: sets 0.06 apart
    out = evaluate_exact(p, [1.0, 0.5, 0.0, -0.5, -1.0, 0.25])
    # s = 1: PB only -> IN_R the VL shoulder (0.30 to 0.36), centroid 0.30 + 2/3 * 0.06;
    # IN_L the VS shoulder, 0.12 + 1/3 * 0.06
    # s = 0.5: PS only -> triangles L (0.24, 0.30, 0.36) and S (0.12, 0.18, 0.24): their peaks
    # s = 0.25: ZE and PS at 0.5 each -> a plateau symmetric about 0.27 (IN_R), 0.21 (IN_L)
    want = [(0.34, 0.14), (0.30, 0.18), (0.24, 0.24), (0.18, 0.30), (0.14, 0.34), (0.27, 0.21)]
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-12)   # tolerance: rounding


def test_out_of_range_inputs_are_clipped_in_the_algorithm_too():
    p = FuzzyInertiaParams()
    np.testing.assert_array_equal(evaluate_exact(p, [3.0, -7.0]), evaluate_exact(p, [1.0, -1.0]))


def test_fast_path_interpolates_linearly_between_its_table_nodes():
    p = FuzzyInertiaParams(table_nodes=5, IN_max=0.42)   # nodes at -1, -0.5, 0, 0.5, 1
    f = FuzzyInertia(p)
    nodes = evaluate_exact(p, np.linspace(-1.0, 1.0, 5))
    for s, (i, frac) in {0.1: (2, 0.2), -0.8: (0, 0.4), 0.75: (3, 0.5), 0.999: (3, 0.998)}.items():
        want = nodes[i] + frac * (nodes[i + 1] - nodes[i])
        np.testing.assert_allclose(f.from_input(s), want, rtol=0, atol=1e-14)   # tolerance: rounding
    assert f.from_input(1.0) == tuple(nodes[-1]) and f.from_input(-1.0) == tuple(nodes[0])
    assert f.from_input(0.5) == tuple(nodes[3])
    # estimate: input_scale * sin(e_phi), clipped
    g = FuzzyInertia(FuzzyInertiaParams(table_nodes=5, IN_max=0.42, input_scale=0.5))
    assert g.estimate(np.pi / 2) == f.from_input(0.5)
    assert g.estimate(-np.pi / 6) == pytest.approx(f.from_input(-0.25), abs=1e-15)


def test_trimf_shapes():
    x = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 3.0])
    np.testing.assert_array_equal(trimf(x, [0.0, 1.0, 2.0]), [0.0, 0.5, 1.0, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(trimf(x, [0.0, 0.0, 2.0]), [1.0, 0.75, 0.5, 0.25, 0.0, 0.0])   # left shoulder
    np.testing.assert_array_equal(trimf(x, [1.0, 3.0, 3.0]), [0.0, 0.0, 0.0, 0.25, 0.5, 1.0])   # right shoulder
    with pytest.raises(ValueError, match="a <= b <= c, got 2.0, 1.0, 3.0"):
        trimf(x, [2.0, 1.0, 3.0])


def test_universe_sizes_must_put_the_set_vertices_on_points():
    with pytest.raises(ValueError, match="input_points: must be 4 k \\+ 1, got 203"):
        FuzzyInertiaParams(input_points=203)
    FuzzyInertiaParams(input_points=9, output_points=13)   # 4 k + 1, not 5 k + 1
    with pytest.raises(ValueError, match="output_points: must be 4 k \\+ 1, got 240"):
        FuzzyInertiaParams(output_points=240)
    with pytest.raises(ValueError, match="must exceed IN_min = 0.3, got 0.3"):
        FuzzyInertiaParams(IN_min=0.3, IN_max=0.3)


def test_fast_path_clips_inputs_just_outside_the_universe():
    f = FuzzyInertia()
    assert f.from_input(-1.5) == f.from_input(-1.0) and f.from_input(1.5) == f.from_input(1.0)


def test_reference_definition_takes_its_parameters_and_clips_its_input():
    from wmr_cosim.components.fuzzy import reference_simulation

    p = FuzzyInertiaParams(IN_min=0.2, IN_max=0.4)
    sim = reference_simulation(p)
    got = []
    for s in (0.3, -0.6, 1.7):
        sim.input["sin_phi_error"] = s
        sim.compute()
        got.append((sim.output["IN_R"], sim.output["IN_L"]))
    # scikit-fuzzy itself, to its rounding (test_fuzzy.py, at the default parameters)
    np.testing.assert_allclose(got, evaluate_exact(p, [0.3, -0.6, 1.0]), rtol=0, atol=1e-12)


def test_tables_are_saved_into_new_folders_and_found_in_any_listed_folder(tmp_path, monkeypatch):
    import wmr_cosim.components.fuzzy as fz

    p = FuzzyInertiaParams(IN_max=0.55, table_nodes=41)   # a set no other test caches
    computed = evaluate_exact(p, np.linspace(-1.0, 1.0, 41))
    path = fz.save_table(p, tmp_path / "new" / "folder")
    np.testing.assert_array_equal(np.load(path), computed.T)
    # mark it, so that a load shows; the first listed folder has no table, the second a broken one
    marked = computed.T.copy()
    marked[0, 7] += 1.0
    np.save(path, marked)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / path.name).write_bytes(b"not a numpy file")
    monkeypatch.setattr(fz, "TABLE_DIRS", [tmp_path / "empty", tmp_path / "broken", path.parent])
    fz._cached_table.cache_clear()
    try:
        # node 7 of 41 is the input -1 + 7 / 20 (tolerance: rounding of that input)
        assert FuzzyInertia(p).from_input(-0.65)[0] == pytest.approx(computed[7, 0] + 1.0, abs=1e-9)
    finally:
        fz._cached_table.cache_clear()
