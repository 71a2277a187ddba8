"""Names: SSP element names as instance names (identifiers) and back.

An SSP name that is not an identifier (``gain-1``) becomes one by :func:`safe_name`
(``gain_x2d_1``), reversibly: the export writes instance names decoded by :func:`ssp_name`, so a
component imported as ``gain_x2d_1`` is exported as ``gain-1`` again. A component of a nested
system gets the names of the systems above it, joined by :data:`HIERARCHY_SEPARATOR`
(``sub__gain``).
"""
from __future__ import annotations

import re
import sys

_ESCAPE = re.compile(r"_x([0-9a-f]+)_")
_UNDERSCORE_TO_ESCAPE = re.compile(r"_x[0-9a-f]")
#: Separator of the levels of a flattened nested system in an instance name.
HIERARCHY_SEPARATOR = "__"


def safe_name(name: str) -> str:
    """An identifier for an SSP element name, reversible with :func:`ssp_name`.

    Letters and digits of ASCII stay, and ``_`` too; any other character ``c`` (and a
    leading digit) becomes ``_x<hex code of c>_``, so ``gain-1`` -> ``gain_x2d_1``. An
    ``_`` that is followed by ``x`` and a lowercase hex digit is escaped as ``_x5f_`` so the
    escapes stay unambiguous. A name that is an identifier without such a sequence is
    returned unchanged.
    """
    out = []
    for i, ch in enumerate(name):
        if ch.isascii() and ch.isalnum() and not (i == 0 and ch.isdigit()):
            out.append(ch)
        elif ch == "_" and not _UNDERSCORE_TO_ESCAPE.match(name, i):
            out.append(ch)
        else:
            out.append(f"_x{ord(ch):x}_")
    return "".join(out)


def ssp_name(name: str) -> str:
    """The SSP element name of an instance name: the inverse of :func:`safe_name`."""

    def sub(m: re.Match) -> str:
        code = int(m.group(1), 16)
        return chr(code) if code <= sys.maxunicode else m.group(0)

    return _ESCAPE.sub(sub, name)
