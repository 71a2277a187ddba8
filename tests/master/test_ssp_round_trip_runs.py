"""An exported system, imported back, runs to the same rows: ``=>`` and the sampling survive the
SSP archive (our ``org.wmr-cosim`` annotation), where they used to become ``->`` and the
default sampling (a one-step-late command, 73 um on the paper's circle)."""
from __future__ import annotations

import numpy as np
import pytest

from wmr_cosim.cli import main
from wmr_cosim.master import load_system


@pytest.mark.parametrize("arrow, sampling", [("=>", None), ("->", "newest"), ("=>", "sampled")])
def test_export_then_import_runs_to_the_same_rows(mass_spring, tmp_path, arrow, sampling):
    toml = mass_spring(sampling=sampling)
    toml.write_text(toml.read_text().replace('"spring -> mass"', f'"spring {arrow} mass"'))
    original = load_system(toml)
    assert main(["export-ssp", str(toml), str(tmp_path / "ms.ssp")]) == 0
    back = tmp_path / "imported" / "ms.toml"
    assert main(["import-ssp", str(tmp_path / "ms.ssp"), str(back)]) == 0
    again = load_system(back)
    assert [str(c) for c in again.connections] == [str(c) for c in original.connections]
    assert again.sampling == original.sampling
    a, b = original.run(out=False, progress=False), again.run(out=False, progress=False)
    for name in a.dtype.names:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_without_the_annotation_the_import_is_sampled_with_plain_connections(mass_spring,
                                                                             tmp_path):
    # What another tool's archive gives: the SSD without our annotation.
    import zipfile

    toml = mass_spring()
    toml.write_text(toml.read_text().replace('"spring -> mass"', '"spring => mass"'))
    assert main(["export-ssp", str(toml), str(tmp_path / "ms.ssp")]) == 0
    plain = tmp_path / "plain.ssp"
    with zipfile.ZipFile(tmp_path / "ms.ssp") as zin, zipfile.ZipFile(plain, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                text = data.decode()
                start = text.index('<ssc:Annotation type="org.wmr-cosim">')
                end = text.index("</ssc:Annotation>", start) + len("</ssc:Annotation>")
                data = (text[:start] + text[end:]).encode()
            zout.writestr(item, data)
    back = tmp_path / "imported" / "plain.toml"
    assert main(["import-ssp", str(plain), str(back)]) == 0
    system = load_system(back)
    assert all(not c.same_step for c in system.connections) and system.sampling == "sampled"
