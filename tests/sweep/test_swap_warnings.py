"""An FMU swap is checked as quietly as the study loads its systems (issue 30, found by the
mutation tests of the sweeps): a system with an input nobody feeds loads without a warning in a
study, and swapping one of its FMUs used to issue that same SystemWarning again (an error under
``-W error`` and pytest) where the study without the swap said nothing. The warning stays
available in the swapped system's ``warnings``. Stand-in FMUs, as in test_mutants_expand_systems.
"""
from __future__ import annotations

import warnings

from wmr_cosim.master.errors import SystemWarning
from wmr_cosim.master.system import load_system
from wmr_cosim.sweep import expand as ex

from .test_mutants_expand_systems import METRICS, folder, load  # noqa: F401 (a fixture)


def _unfed(folder):
    text = (folder / "a.toml").read_text().replace('"plant.x -> controller.x", ', "")
    (folder / "unfed.toml").write_text(text)
    return folder / "unfed.toml"


UNFED = "instance 'controller', variable 'x': input not connected, its start value 0.0 is used"


def test_a_swap_issues_no_warning_and_keeps_it_in_the_systems_warnings(folder):
    path = _unfed(folder)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        base = load_system(path)
    assert [str(w.message) for w in seen if w.category is SystemWarning] == [f"{path}: {UNFED}; connect it or "
                                                                             f"set it under [instances.controller."
                                                                             f"parameters] to silence this"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        new = ex.with_fmus(base, {"controller": folder / "fmus" / "CtlLean.fmu"})
    assert new.warnings == base.warnings and len(new.warnings) == 1 and UNFED in new.warnings[0]
    assert new.instances["controller"].fmu.name == "CtlLean.fmu"


def test_a_study_that_swaps_an_fmu_of_such_a_system_loads_without_a_warning(folder):
    _unfed(folder)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = load(folder, METRICS + '[systems]\nU = "unfed.toml"\n[parameters.c]\nset = "controller.fmu"\n'
                                   'values = ["fmus/Ctl.fmu", "fmus/CtlLean.fmu"]\n')
    assert [r["params"]["c"] for r in s.runs] == ["Ctl.fmu", "CtlLean.fmu"]


def test_other_warnings_of_a_swap_are_not_silenced(folder, monkeypatch):
    # only the system's own SystemWarning: anything else the check warns about still shows
    from wmr_cosim.master import system as system_mod

    base = load_system(folder / "a.toml")
    real = system_mod._check_connections

    def check(system):
        warnings.warn("something else", UserWarning)
        real(system)

    monkeypatch.setattr(system_mod, "_check_connections", check)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        ex.with_fmus(base, {"controller": folder / "fmus" / "CtlLean.fmu"})
    assert [(w.category, str(w.message)) for w in seen] == [(UserWarning, "something else")]
