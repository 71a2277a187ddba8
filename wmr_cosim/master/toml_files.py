"""Reading the project's TOML files (system files, study files): one-line errors for every way a
file or one of its keys can be wrong, shared by :mod:`wmr_cosim.master.system` and the sweeps."""
from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import UserError


def read_toml(path: Path, what: str) -> dict:
    """A TOML file (system or study) as a dict; every way of failing is a one-line UserError."""
    if path.is_dir():
        raise UserError(f"{path}: is a folder, not a {what}; give the path of a .toml file")
    if not path.is_file():
        raise UserError(f"{path}: {what} not found; check the path")
    try:
        data = path.read_bytes()
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise UserError(f"{path}: the {what} is not UTF-8 text (byte 0x{data[e.start]:02x} at "
                        f"offset {e.start}); save it as UTF-8") from None
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{path}: not valid TOML ({e}); fix the syntax") from None
    except OSError as e:
        raise UserError(f"{path}: cannot read the {what} ({e.strerror})") from None


def unknown_keys(path: Path, where: str, table: dict, allowed) -> None:
    """Refuse a key of ``table`` (the table ``where`` of ``path``) that is not in ``allowed``."""
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise UserError(f"{path}: unknown key {extra[0]!r} in {where}; the keys are "
                        f"{', '.join(sorted(allowed))}")


def section(path: Path, doc: dict, key: str, allowed) -> dict:
    """The table ``[key]`` of ``doc`` (empty when absent), checked to be a table of known keys."""
    table = doc.get(key, {})
    if not isinstance(table, dict):
        raise UserError(f"{path}: '{key}' must be a table [{key}]")
    unknown_keys(path, f"[{key}]", table, allowed)
    return table


def name_in(path: Path, table: dict, key: str) -> str:
    """The ``name`` of the table ``[key]``: the file's stem by default, else a non-empty string."""
    name = table.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise UserError(f"{path}: [{key}] name must be a non-empty string")
    return name
