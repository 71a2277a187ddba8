"""Builds of the same sources give the same bytes (fmus/build.py, _make_reproducible): a study's
run ids, which hash the FMUs' bytes, survive a rebuild into another folder."""
from __future__ import annotations

import zipfile

from fmpy import read_model_description

from wmr_cosim.fmus.build import ZIP_DATE_TIME, build_all, fmu_guid, source_digest

NAMES = ["Trajectory", "IafcController", "WmrPlant"]


def test_two_builds_into_two_folders_give_the_same_bytes(tmp_path):
    first = build_all(tmp_path / "a", names=NAMES)
    second = build_all(tmp_path / "b", names=NAMES, force=True)
    assert [p.name for p in first] == [p.name for p in second] == [f"{n}.fmu" for n in NAMES]
    for a, b in zip(first, second):
        assert a.read_bytes() == b.read_bytes(), a.name
    digest = source_digest()
    for path in first:
        md = read_model_description(str(path))
        assert md.guid == fmu_guid(path.stem, digest) and md.generationDateAndTime is None
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
            assert z.testzip() is None
        assert [i.filename for i in infos] == sorted(i.filename for i in infos)
        assert {i.date_time for i in infos} == {ZIP_DATE_TIME}


def test_the_guid_follows_the_sources():
    assert fmu_guid("WmrPlant", "0" * 64) == fmu_guid("WmrPlant", "0" * 64)
    assert fmu_guid("WmrPlant", "0" * 64) != fmu_guid("WmrPlant", "1" * 64)
    assert fmu_guid("WmrPlant", "0" * 64) != fmu_guid("Trajectory", "0" * 64)
