"""The environment a C/C++ FMI host needs to run this install's pythonfmu FMUs.

A pythonfmu FMU's binary (``binaries/linux64/<model>.so``) is *not* linked against
libpython: it expects the Python C API to be already present in the process and the
slave's imports (numpy, scikit-fuzzy, ...) to be importable. Inside a Python process
(fmpy, libcosimpy, ecospy) both hold. In a native host (the ``ecos`` or ``cosim``
command-line programs, ecos' ``proxyfmu`` worker processes, a C++ master) neither does:

* without libpython the FMU fails to load or the host crashes (SIGSEGV) at instantiation;
* without the project's site-packages, the slave's ``import`` fails inside the FMU and
  pythonfmu 0.7 crashes the host (SIGSEGV) instead of returning ``fmi2Error``.

The fix, verified with the ecos command-line host (see ``docs/interop.md``), is:

* ``LD_PRELOAD`` the interpreter's shared ``libpython3.X.so`` (needs a shared build:
  ``sysconfig.get_config_var('Py_ENABLE_SHARED') == 1``);
* ``PYTHONHOME`` = the interpreter's base prefix (where the standard library lives;
  an embedded interpreter cannot guess it from the host's program path);
* ``PYTHONPATH`` = the site-packages of the environment the FMUs were built in (for a
  virtual environment that is the venv's, since ``PYTHONHOME`` cannot point at a venv).

This module depends only on the standard library.
"""

from __future__ import annotations

import os
import site
import sys
import sysconfig
from pathlib import Path

__all__ = ["HostEnvError", "libpython_path", "site_packages", "host_env", "host_env_lines"]


class HostEnvError(RuntimeError):
    """The running interpreter cannot be embedded by a native host (e.g. no shared libpython)."""


def libpython_path() -> Path:
    """Return the shared libpython of the running interpreter.

    Returns
    -------
    pathlib.Path
        The real file (symlinks resolved), e.g.
        ``/root/.pyenv/versions/3.11.7/lib/libpython3.11.so.1.0``.

    Raises
    ------
    HostEnvError
        If the interpreter was built without ``--enable-shared`` and no
        ``libpython3.X.so*`` exists beside its static library.
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    ldlibrary = sysconfig.get_config_var("LDLIBRARY") or ""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    candidates: list[Path] = []
    if ldlibrary.endswith(".so") or ".so." in ldlibrary:
        candidates.append(Path(libdir) / ldlibrary)
    instsoname = sysconfig.get_config_var("INSTSONAME")
    if instsoname:
        candidates.append(Path(libdir) / instsoname)
    multiarch = sysconfig.get_config_var("MULTIARCH") or ""
    for d in filter(None, [libdir, os.path.join(libdir, multiarch) if multiarch else ""]):
        candidates += [Path(d) / f"libpython{version}.so.1.0", Path(d) / f"libpython{version}.so"]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    raise HostEnvError(
        f"no shared libpython{version}.so found for {sys.executable} "
        f"(LDLIBRARY={ldlibrary!r}, LIBDIR={libdir!r}, "
        f"Py_ENABLE_SHARED={sysconfig.get_config_var('Py_ENABLE_SHARED')!r}). "
        "A native FMI host must preload libpython to run pythonfmu FMUs: use a Python built "
        "with --enable-shared (pyenv: PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install "
        f"{sys.version_info.major}.{sys.version_info.minor}.{sys.version_info.micro}) or install "
        f"the distribution's libpython{version} package."
    )


def site_packages() -> list[str]:
    """Return the site-packages directories of the running environment (venv first).

    These hold numpy, scipy and scikit-fuzzy, which the FMUs import.
    """
    dirs = [d for d in site.getsitepackages() if os.path.isdir(d)]
    if site.ENABLE_USER_SITE and os.path.isdir(site.getusersitepackages()):
        dirs.append(site.getusersitepackages())
    # keep order, drop duplicates
    return list(dict.fromkeys(dirs))


def _additions() -> dict[str, str]:
    return {
        "LD_PRELOAD": str(libpython_path()),
        "PYTHONHOME": sys.base_prefix,
        "PYTHONPATH": os.pathsep.join(site_packages()),
    }


def host_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """Return a complete environment for a subprocess that hosts pythonfmu FMUs natively.

    Parameters
    ----------
    base : dict, optional
        Environment to extend; default ``os.environ``. ``LD_PRELOAD`` and ``PYTHONPATH``
        already in it are kept after ours; ``PYTHONHOME`` is replaced.

    Returns
    -------
    dict[str, str]
        ``base`` plus ``LD_PRELOAD``, ``PYTHONHOME`` and ``PYTHONPATH``.

    Raises
    ------
    HostEnvError
        If the interpreter has no shared libpython (see :func:`libpython_path`).
    """
    env = dict(os.environ if base is None else base)
    add = _additions()
    preload = [add["LD_PRELOAD"]] + [p for p in env.get("LD_PRELOAD", "").replace(" ", ":").split(":")
                                     if p and p != add["LD_PRELOAD"]]
    env["LD_PRELOAD"] = ":".join(preload)
    env["PYTHONHOME"] = add["PYTHONHOME"]
    paths = add["PYTHONPATH"].split(os.pathsep)
    paths += [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p not in paths]
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def host_env_lines() -> list[str]:
    """Return POSIX shell lines that prepare a shell for a native FMI host.

    Example output for this install::

        export LD_PRELOAD="/root/.pyenv/versions/3.11.7/lib/libpython3.11.so.1.0${LD_PRELOAD:+:$LD_PRELOAD}"
        export PYTHONHOME="/root/.pyenv/versions/3.11.7"
        export PYTHONPATH="/work/main/.venv/lib/python3.11/site-packages${PYTHONPATH:+:$PYTHONPATH}"

    Use it as ``eval "$(wmr-cosim host-env)"`` before running e.g. ``ecos simulate``.

    Raises
    ------
    HostEnvError
        If the interpreter has no shared libpython (see :func:`libpython_path`).
    """
    add = _additions()

    def q(value: str) -> str:
        # double quotes so that ${VAR:+...} expands; escape what is special inside them
        return value.replace("\\", "\\\\").replace('"', '\\"').replace("$", "\\$").replace("`", "\\`")

    return [
        f'export LD_PRELOAD="{q(add["LD_PRELOAD"])}${{LD_PRELOAD:+:$LD_PRELOAD}}"',
        f'export PYTHONHOME="{q(add["PYTHONHOME"])}"',
        f'export PYTHONPATH="{q(add["PYTHONPATH"])}${{PYTHONPATH:+:$PYTHONPATH}}"',
    ]


if __name__ == "__main__":  # pragma: no cover - convenience: python -m wmr_cosim.hosts.env
    try:
        print("\n".join(host_env_lines()))
    except HostEnvError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
