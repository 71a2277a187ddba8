"""The shipped system and study files: where they are, and ``wmr-cosim examples DIR``.

They are package data (``wmr_cosim.systems``, ``wmr_cosim.studies``), so they are found the
same way in a checkout and in a wheel install. ``copy_examples`` puts editable copies into a
folder of the user's with the checkout's layout: ``DIR/systems``, ``DIR/studies`` and the FMUs
in ``DIR/build/fmus``, where the files' relative ``fmu = "../build/fmus/X.fmu"`` paths point,
and results in ``DIR/results`` (the files' ``output``). With ``fmi_version=3`` the FMUs are built
as FMI 3.0 into ``DIR/build/fmus3`` and the copied system files point there instead.
"""
from __future__ import annotations

import importlib.resources
import shutil
from pathlib import Path

from .errors import UserError

#: what ``wmr-cosim examples`` copies
KINDS = ("systems", "studies")
#: every shipped data folder (the documentation too: ``wmr-cosim docs``)
DATA = (*KINDS, "docs")


def shipped_dir(kind: str) -> Path:
    """The folder of the shipped ``systems`` or ``studies`` (a real folder: pip never installs zipped)."""
    if kind not in DATA:
        raise ValueError(f"kind must be one of {DATA}, not {kind!r}")
    try:
        return Path(str(importlib.resources.files(f"wmr_cosim.{kind}")))
    except ModuleNotFoundError:
        # An editable install in setuptools' compat mode puts only the checkout's root on
        # sys.path: the data folders that pyproject's package-dir maps are beside the package.
        beside = Path(__file__).resolve().parents[2] / kind
        if (beside / "__init__.py").is_file():
            return beside
        raise


def shipped_files(kind: str) -> list[Path]:
    return sorted(shipped_dir(kind).glob("*.md" if kind == "docs" else "*.toml"))


def _shipped(kind: str, name: str, what: str) -> Path:
    suffix = ".md" if kind == "docs" else ".toml"
    path = shipped_dir(kind) / f"{name.removesuffix(suffix)}{suffix}"
    if not path.is_file():
        known = ", ".join(p.stem for p in shipped_files(kind))
        raise UserError(f"no {what} named {name!r}; the {what.split()[-1]}s are {known}")
    return path


def shipped_system(name: str) -> Path:
    """The shipped system file ``name`` (without ``.toml``), e.g. ``iafc_circle``."""
    return _shipped("systems", name, "shipped system")


def shipped_doc(name: str) -> Path:
    """The shipped documentation page ``name`` (``hil`` or ``hil.md``)."""
    return _shipped("docs", name, "documentation page")


#: where the shipped system files' relative FMU paths point, and where they point in copies
#: made with ``fmi_version=3`` (``fmus/build.py``'s default folders, relative to ``systems/``)
FMU_PREFIX = {2: '"../build/fmus/', 3: '"../build/fmus3/'}


def examples_fmu_dir(dest: Path, fmi_version: int = 2) -> Path:
    """Where ``copy_examples(dest, fmi_version=...)`` builds the FMUs."""
    return Path(dest) / "build" / ("fmus3" if fmi_version == 3 else "fmus")


def copy_examples(dest: Path, *, force: bool = False, build: bool = True, log=None,
                  fmi_version: int = 2) -> list[Path]:
    """Copy the shipped systems and studies into ``dest`` and (``build``) build the FMUs into
    ``dest/build/fmus``; returns the files written. Existing files are kept unless ``force``.

    ``fmi_version=3``: the FMUs are FMI 3.0 ones (pythonfmu3) in ``dest/build/fmus3``, and the
    copied system files' ``fmu = "../build/fmus/X.fmu"`` read ``"../build/fmus3/X.fmu"``."""
    if fmi_version not in FMU_PREFIX:
        raise ValueError(f"FMI version {fmi_version!r}: the examples' FMUs are FMI 2 or 3")
    dest = Path(dest)
    plan = [(src, dest / kind / src.name) for kind in KINDS for src in shipped_files(kind)]
    clash = [str(d) for _, d in plan if d.exists()]
    if clash and not force:
        raise UserError(f"{clash[0]} exists ({len(clash)} file(s) would be replaced); "
                        f"choose an empty folder or pass --force to overwrite")
    written = []
    for src, dst in plan:
        dst.parent.mkdir(parents=True, exist_ok=True)
        if fmi_version == 2 or dst.parent.name != "systems":
            shutil.copyfile(src, dst)
        else:
            text = src.read_text(encoding="utf-8").replace(FMU_PREFIX[2], FMU_PREFIX[fmi_version])
            dst.write_text(text, encoding="utf-8")
        written.append(dst)
    if build:
        from wmr_cosim.fmus.build import build_all

        written += build_all(examples_fmu_dir(dest, fmi_version), log=log, fmi_version=fmi_version)
    return written
