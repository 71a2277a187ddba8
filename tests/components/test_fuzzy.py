"""Fuzzy IN estimator: fast path against scikit-fuzzy's ControlSystemSimulation, and its shape."""
import numpy as np
import pytest

from wmr_cosim.components.fuzzy import FuzzyInertia, FuzzyInertiaParams, evaluate_exact, reference_simulation


@pytest.fixture(scope="module")
def reference_values():
    xs = np.concatenate([np.linspace(-1.0, 1.0, 1001), np.random.default_rng(5).uniform(-1, 1, 300)])
    sim = reference_simulation()
    out = []
    for v in xs:
        sim.input["sin_phi_error"] = v
        sim.compute()
        out.append((sim.output["IN_R"], sim.output["IN_L"]))
    return xs, np.array(out)


def test_fast_path_equals_skfuzzy(reference_values):
    xs, ref = reference_values
    fast = FuzzyInertia()
    got = np.array([fast.from_input(v) for v in xs])
    # The README and docs/model.md claim 2e-7 kg m^2: linear interpolation between 4001 nodes of
    # the (piecewise smooth) centroid, observed 1.46e-7.
    assert np.max(np.abs(got - ref)) <= 2e-7


def test_vectorised_algorithm_equals_skfuzzy_to_rounding(reference_values):
    xs, ref = reference_values
    assert np.max(np.abs(evaluate_exact(FuzzyInertiaParams(), xs) - ref)) <= 1e-12


def test_out_of_range_inputs_are_clipped():
    f = FuzzyInertia()
    assert f.from_input(5.0) == f.from_input(1.0)
    assert f.from_input(-3.0) == f.from_input(-1.0)
    with pytest.raises(ValueError, match="NaN"):
        f.from_input(float("nan"))


def test_equal_at_zero_error_monotone_and_in_band():
    f = FuzzyInertia()
    r0, l0 = f.from_input(0.0)
    assert r0 == pytest.approx(l0, abs=1e-12) == pytest.approx(0.24)
    xs = np.linspace(-1, 1, 2001)
    vals = np.array([f.from_input(v) for v in xs])
    assert np.all(np.diff(vals[:, 0]) >= -1e-15)   # IN_R rises with sin(phi_error)
    assert np.all(np.diff(vals[:, 1]) <= 1e-15)    # IN_L falls
    assert vals.min() >= 0.12 and vals.max() <= 0.36


def test_band_and_scale_are_parameters():
    f = FuzzyInertia(FuzzyInertiaParams(IN_min=0.2, IN_max=0.4, input_scale=2.0))
    assert f.from_input(0.0)[0] == pytest.approx(0.3)
    assert f.estimate(np.arcsin(0.25)) == f.from_input(0.5)
    with pytest.raises(ValueError, match="IN_max"):
        FuzzyInertiaParams(IN_min=0.3, IN_max=0.2)


def test_shipped_table_is_used_and_equals_the_computed_one(tmp_path, monkeypatch):
    import wmr_cosim.components.fuzzy as fz

    p = FuzzyInertiaParams(IN_max=0.5, table_nodes=101)   # a set no other test caches
    path = fz.save_table(p, tmp_path)
    assert path.name == fz.table_key(p) + ".npy"
    computed = evaluate_exact(p, np.linspace(-1.0, 1.0, p.table_nodes))
    monkeypatch.setattr(fz, "TABLE_DIRS", [tmp_path])
    # Mark the file so that a load is distinguishable from a computation.
    marked = np.load(path)
    marked[0, 50] += 1.0
    np.save(path, marked)
    fz._cached_table.cache_clear()
    r, l = fz._table(p)
    assert r[50] == computed[50, 0] + 1.0 and list(l) == computed[:, 1].tolist()
    # A table of the wrong shape, NaN or a broken file is ignored: computed instead.
    for bad in (np.zeros((2, 7)), np.full((2, 101), np.nan)):
        np.save(path, bad)
        fz._cached_table.cache_clear()
        assert list(fz._table(p)[0]) == computed[:, 0].tolist()
    path.write_bytes(b"not a numpy file")
    fz._cached_table.cache_clear()
    assert list(fz._table(p)[0]) == computed[:, 0].tolist()
    fz._cached_table.cache_clear()


def test_table_key_depends_on_the_table_fields_only():
    from wmr_cosim.components.fuzzy import table_key

    base = FuzzyInertiaParams()
    assert table_key(base) == table_key(FuzzyInertiaParams(input_scale=2.0))
    assert table_key(base) != table_key(FuzzyInertiaParams(IN_max=0.4))
    assert table_key(base) != table_key(FuzzyInertiaParams(table_nodes=2001))


def test_trimf_is_scikit_fuzzys_bit_for_bit():
    import skfuzzy

    from wmr_cosim.components.fuzzy import FuzzyInertiaParams, _even_triangles, _universes

    for p in (FuzzyInertiaParams(), FuzzyInertiaParams(IN_min=0.05, IN_max=0.9),
              FuzzyInertiaParams(input_points=1001, output_points=333)):
        for u in _universes(p):
            for ours, theirs in zip(_even_triangles(u), _even_triangles(u, skfuzzy.trimf)):
                assert np.array_equal(ours, theirs)


def test_a_table_of_other_parameters_needs_no_scikit_fuzzy():
    import subprocess
    import sys

    code = ("import sys; sys.modules['skfuzzy'] = None\n"
            "from wmr_cosim.components.fuzzy import FuzzyInertia, FuzzyInertiaParams\n"
            "print(FuzzyInertia(FuzzyInertiaParams(IN_max=0.5)).estimate(0.0))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    r, l = eval(p.stdout)
    assert r == pytest.approx(0.31, abs=1e-3) and l == pytest.approx(0.31, abs=1e-3)
