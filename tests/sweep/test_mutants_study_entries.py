"""Study entries the first mutation run of the sweeps showed untested (issue 30): the messages of
``[study] name`` and of a bad distribution read through a study file, a distribution given as a
list or table (a TypeError traceback before, now the one-line refusal), a run whose later value
is bad after an earlier one was checked, a study that overrides only the step, and which
warnings a study's load silences. Stand-in FMUs, as in test_mutants_expand_systems.
"""
from __future__ import annotations

import textwrap
import warnings

import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import study as study_mod

from .test_mutants_expand_systems import METRICS, folder, load, refusal  # noqa: F401 (a fixture)

SYS = '[systems]\nA = "a.toml"\n'


def _error(tmp_path, text: str) -> str:
    """The message of a study refused before its systems are read."""
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(text))
    with pytest.raises(UserError) as e:
        study_mod.load_study(path)
    assert str(e.value).startswith(f"{path}: ")
    return str(e.value)[len(f"{path}: "):]


@pytest.mark.parametrize("name", ['""', "3"])
def test_a_bad_study_name_is_named_in_the_study_table(tmp_path, name):
    assert _error(tmp_path, f"[study]\nname = {name}\n" + SYS) == "[study] name must be a non-empty string"


@pytest.mark.parametrize("dist", ['["uniform"]', '{ kind = "uniform" }'])
def test_a_distribution_that_is_no_name_is_refused_in_one_line(tmp_path, dist):
    # was TypeError: unhashable type ('list', 'dict'), a traceback instead of the message
    shown = "['uniform']" if dist.startswith("[") else "{'kind': 'uniform'}"
    msg = _error(tmp_path, SYS + f'[parameters.p]\nset = "a.b"\ndistribution = {dist}\nlow = 0\nhigh = 1\n')
    assert msg == (f"[parameters.p]: unknown distribution {shown}; use one of uniform, normal, lognormal, "
                   f"loguniform, integers, choice")


@pytest.mark.parametrize("spec, text", [
    ('distribution = "uniform"\nlow = 2\nhigh = 1', "low = 2 > high = 1: an empty range"),
    ('distribution = "normal"\nmean = 0', "distribution 'normal' needs mean and std"),
])
def test_a_bad_distribution_in_a_study_names_its_entry(tmp_path, spec, text):
    assert _error(tmp_path, "[study]\nsamples = 2\n" + SYS + f'[parameters.p]\nset = "a.b"\n{spec}\n') == (
        f"[parameters.p]: {text}")


def test_a_runs_later_value_is_checked_after_an_earlier_one_was(folder):
    # k = 1.0 is checked with the first run; the second run's r = 5.0 must still be checked
    msg = refusal(folder, METRICS + SYS + '[parameters.k]\nset = "controller.gain"\nvalues = [1.0]\n'
                                          '[parameters.r]\nset = "plant.r"\nvalues = [0.5, 5.0]\n')
    assert msg.startswith(f"[parameters.r] sets plant.r = 5.0 on system A: {folder / 'a.toml'}: ")


def test_a_study_that_sets_only_the_step_has_it_checked(folder):
    msg = refusal(folder, '[study]\nstep = 3.0\nmetrics_from = 0.0\nmetrics = ["table1"]\n' + SYS)
    assert msg.startswith(f"[study] stop/step for system A: {folder / 'a.toml'}: ")
    s = load(folder, '[study]\nstep = 0.5\nmetrics_from = 1.5\nmetrics = ["table1"]\n' + SYS)
    assert s.runs[0]["step"] == 0.5


def test_a_load_silences_the_systems_warnings_only(folder, monkeypatch):
    from wmr_cosim.master import system as system_mod

    real = system_mod._check_connections

    def check(system):
        warnings.warn("something else", UserWarning)
        real(system)

    monkeypatch.setattr(system_mod, "_check_connections", check)
    with pytest.warns(UserWarning, match="something else"):
        load(folder, METRICS + SYS)
