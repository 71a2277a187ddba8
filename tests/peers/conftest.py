"""The Reference FMUs and fmusim, built once per session by tools/reference_fmus.py into
build/reference_fmus/ (from a copy of ../shared/third_party/Reference-FMUs-0.0.39, or of
$WMR_COSIM_REFERENCE_FMUS). Missing sources or build tools skip the tests with a line saying what
they need."""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _builder():
    spec = importlib.util.spec_from_file_location("reference_fmus", ROOT / "tools" / "reference_fmus.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@dataclass(frozen=True)
class Reference:
    folder: Path
    fmusim: Path | None
    fmusim_problem: str

    def fmu(self, version: int, model: str) -> Path:
        return self.folder / f"fmi{version}" / f"{model}.fmu"


@pytest.fixture(scope="session")
def reference() -> Reference:
    b = _builder()
    if not (b.source_dir() / "CMakeLists.txt").is_file():
        pytest.skip(f"needs the Reference FMUs' sources at {b.source_dir()} (../shared/third_party/"
                    f"Reference-FMUs-0.0.39; set WMR_COSIM_REFERENCE_FMUS to point elsewhere)")
    out = ROOT / "build" / "reference_fmus"
    try:
        b.build(out, fmusim=False)
    except b.BuildError as e:
        pytest.skip(f"cannot build the Reference FMUs: {e}")
    try:
        b.build(out, fmusim=True)
        return Reference(out, out / "fmusim", "")
    except b.BuildError as e:
        return Reference(out, None, str(e))


@pytest.fixture(scope="session")
def fmusim(reference) -> Path:
    if reference.fmusim is None:
        pytest.skip(f"needs fmusim: {reference.fmusim_problem}")
    return reference.fmusim
