"""Master algorithms, by the name a system file's ``[system] algorithm`` gives.

Adding one: a module here with an :class:`~.base.Algorithm` subclass, and one entry in
:data:`ALGORITHMS`. The system file's validation, the CLI and the engine take it from here.
"""
from __future__ import annotations

from .base import Algorithm
from .gauss_seidel import GaussSeidel
from .jacobi import Jacobi

#: name -> algorithm class
ALGORITHMS: dict[str, type[Algorithm]] = {
    GaussSeidel.name: GaussSeidel,
    Jacobi.name: Jacobi,
}

__all__ = ["ALGORITHMS", "Algorithm", "GaussSeidel", "Jacobi"]
