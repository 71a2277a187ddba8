"""Near-name suggestions for a variable name that an FMU does not have (``--set controller.Kp=5``
on a controller whose gains are ``Kpx``, ``Kpy``, ...): the names a user could have meant, by
:func:`difflib.get_close_matches`, among the variables that could take the same role."""
from __future__ import annotations

import difflib

#: What a name was used for -> the causalities of the variables it could have meant.
ROLES = {"value": ("parameter", "input"), "input": ("input",), "output": ("output",), "any": None}


def near_names(name: str, variables, role: str = "any", n: int = 4) -> list[str]:
    """The names of ``variables`` (fmpy ScalarVariables, or a {name: variable} mapping) close to
    ``name``: a different case first, then the names it begins, then :func:`difflib.get_close_matches`
    (cutoff 0.6); at most ``n``."""
    seq = list(variables.values()) if isinstance(variables, dict) else list(variables)
    causalities = ROLES[role]
    names = [v.name for v in seq if causalities is None or v.causality in causalities]
    same_case = [c for c in names if c.lower() == name.lower() and c != name]
    # Kp against Kpx, Kpy, Kpphi: the names it starts (2 characters or more), in declaration order
    starts = [c for c in names if len(name) >= 2 and c.lower().startswith(name.lower()) and c != name]
    close = difflib.get_close_matches(name, names, n=n, cutoff=0.6)
    found: list[str] = []
    for c in same_case + starts + close:
        if c not in found:
            found.append(c)
    return found[:n]


def did_you_mean(names: list[str]) -> str:
    """``did you mean 'a'?``, ``did you mean 'a' or 'b'?``, ``did you mean 'a', 'b' or 'c'?``."""
    quoted = [f"'{n}'" for n in names]
    return "did you mean " + (", ".join(quoted[:-1]) + " or " + quoted[-1] if len(quoted) > 1
                              else quoted[0]) + "?"


def unknown_value_target(system, key: str) -> str | None:
    """The one-line message for ``--set INST.VAR=...`` when ``VAR`` is not a variable of the
    instance and near names exist (parameters and inputs), else None (the system's own check
    then reports it)."""
    inst_name, _, var = key.partition(".")
    inst = system.instances.get(inst_name)
    if inst is None or not var or var in inst.variables:
        return None
    near = near_names(var, inst.variables, "value")
    if not near:
        return None
    return (f"{system.path}: instance '{inst_name}', variable '{var}' is given a value but "
            f"{inst.fmu.name} has no such variable; {did_you_mean(near)} (`wmr-cosim info "
            f"{inst.fmu.name}` lists its variables)")
