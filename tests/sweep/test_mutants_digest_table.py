"""What the first mutation run of the sweeps left of ``run_ids`` and ``table`` (issue 30): a system
file's digest for any TOML document (no instances, an instance without an FMU, dates), and the
refusal to read a Parquet table without pyarrow, with its exact text."""
from __future__ import annotations

import hashlib
import json

import pytest

from wmr_cosim.master.errors import UserError
from wmr_cosim.sweep import run_ids, table


def _sha(doc) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def test_the_digest_of_a_file_without_instances():
    assert run_ids.system_digest(b'[system]\nstop = 1.0\noutput = "x.csv"\n') == _sha({"system": {"stop": 1.0}})


def test_the_digest_of_an_instance_without_an_fmu_entry():
    text = b'[instances.p]\nrecord = ["x"]\n[instances.q]\nfmu = "Q.fmu"\n'
    assert run_ids.system_digest(text) == _sha({"instances": {"p": {"record": ["x"]}, "q": {}}})


def test_a_date_in_the_file_is_hashed_as_its_text():
    # TOML has dates, JSON has not: they are hashed as their ISO text
    text = b"[system]\nstop = 1.0\nwritten = 2026-12-21\n"
    want = _sha({"system": {"stop": 1.0, "written": "2026-12-21"}})
    assert run_ids.system_digest(text) == want


def test_a_parquet_table_without_pyarrow_says_how_to_install_it(tmp_path, monkeypatch):
    path = tmp_path / "t.parquet"
    path.write_bytes(b"PAR1")
    monkeypatch.setattr(table, "_have_pyarrow", lambda: False)
    with pytest.raises(UserError) as e:
        table.read_table(path)
    assert str(e.value) == f"{path}: reading a Parquet study table needs pyarrow: pip install 'wmr-cosim[parquet]'"
