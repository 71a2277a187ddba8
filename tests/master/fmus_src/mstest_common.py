"""Shared helpers for the master's test FMUs (bundled into each of them).

pythonfmu 0.7 writes neither units nor ModelStructure dependencies; the master's
validation needs both, so every test slave passes its units and its direct-feedthrough
dependencies here and gets a complete modelDescription back.  The module name is
prefixed ``mstest_`` because pythonfmu imports bundled modules into one interpreter by
name (PythonFMU #228); the content is identical in every FMU that bundles it.
"""
from xml.etree.ElementTree import Element, SubElement


def augment_xml(slave, root: Element, units: dict, deps: dict) -> Element:
    """Add ``unit`` attributes, UnitDefinitions and output ``dependencies`` to ``root``.

    ``units`` maps a variable name to its unit; ``deps`` maps an output name to the list
    of input names it depends on at the same instant (an empty list: no feedthrough).
    """
    names = [v.name for v in slave.vars.values()]
    index = {n: i + 1 for i, n in enumerate(names)}
    for sv in root.find("ModelVariables"):
        unit = units.get(sv.get("name"))
        if unit is not None:
            typed = sv.find("Real")
            typed.set("unit", unit)
    used = sorted(set(units.values()))
    if used:
        ud = Element("UnitDefinitions")
        for u in used:
            SubElement(ud, "Unit", name=u)
        # UnitDefinitions must come right after the CoSimulation element (FMI 2.0 schema).
        pos = list(root).index(root.find("CoSimulation")) + 1
        root.insert(pos, ud)
    outputs = root.find("ModelStructure/Outputs")
    if outputs is not None:
        for unknown in outputs:
            name = names[int(unknown.get("index")) - 1]
            if name in deps:
                unknown.set("dependencies", " ".join(str(index[d]) for d in deps[name]))
    return root
