"""The world the bad-input catalogue runs in: the shipped examples and FMUs, built once."""
from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def world(tmp_path_factory) -> Path:
    """``wmr-cosim examples`` output (systems/, studies/, build/fmus/) plus broken FMU variants
    made from the built ones: damaged CRC, no modelDescription, FMI 3.0, no binary for this
    platform, a text file named .fmu."""
    from wmr_cosim.master.examples import copy_examples

    root = tmp_path_factory.mktemp("catalogue_world")
    copy_examples(root)
    fmus = root / "build" / "fmus"
    broken = root / "broken"
    broken.mkdir()
    plant = fmus / "WmrPlant.fmu"
    data = bytearray(plant.read_bytes())
    with zipfile.ZipFile(plant) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(".py") and i.compress_size > 200)
    # flip a byte inside a member's compressed data: the CRC check fails, the archive still opens
    offset = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2
    data[offset] ^= 0xFF
    (broken / "WmrPlant_crc.fmu").write_bytes(bytes(data))
    # FMI 1.0 is the version the master refuses (FMI 2.0 and 3.0 run: docs/fmi_kinds.md)
    _rewrite(plant, broken / "WmrPlant_fmi1.fmu",
             lambda n, d: d.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"') if n == "modelDescription.xml" else d)
    _rewrite(plant, broken / "WmrPlant_nomd.fmu", lambda n, d: None if n == "modelDescription.xml" else d)
    _rewrite(plant, broken / "WmrPlant_nobinary.fmu", lambda n, d: None if n.startswith("binaries/linux") else d)
    (broken / "WmrPlant_text.fmu").write_text("not an FMU\n")
    shutil.copytree(fmus, root / "fmus_copy")
    from wmr_cosim.cli import main

    assert main(["export-ssp", str(root / "systems" / "iafc_circle.toml"), str(root / "shipped.ssp")]) == 0
    return root


def _rewrite(src: Path, dst: Path, edit) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = edit(item.filename, zin.read(item.filename))
            if data is not None:
                zout.writestr(item, data)
