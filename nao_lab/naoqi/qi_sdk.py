"""Lazy access to the optional ``qi`` SDK (the libqi Python bindings, ``nao-lab[naoqi]``).

Only the NAOqi backend and the NAOqi emulator need qi; everything else in nao-lab imports
without it. They call :func:`load_qi` when they start, never at import.
"""

from __future__ import annotations

import importlib
import logging
from types import ModuleType

from nao_lab.errors import MissingDependencyError

#: The command that installs the SDK.
QI_INSTALL_HINT = "pip install 'nao-lab[naoqi]'"


def load_qi() -> ModuleType:
    """Import and return the ``qi`` module.

    libqi logs to stderr on its own (for instance a warning for every process that creates a
    session without a ``qi.Application``). Its log level follows the ``nao_lab`` Python logger:
    debug when that logger is at debug level, errors only otherwise.

    Raises:
        MissingDependencyError: qi is not installed; the message gives the install command.
    """
    try:
        qi = importlib.import_module("qi")
    except ImportError:
        raise MissingDependencyError("qi", QI_INSTALL_HINT) from None
    verbose = logging.getLogger("nao_lab").isEnabledFor(logging.DEBUG)
    qi.logging.setLevel(qi.logging.DEBUG if verbose else qi.logging.ERROR)
    return qi
