"""pinocchio, as every module of nao-lab imports it: ``from nao_lab.model.pin import pin``.

qi 3.1.5 and pinocchio's collision library (coal) ship conflicting native libraries: when
coal loads first, qi's error paths break (a refused connection never completes, a failed
listen reports std::bad_alloc) and a qi call in flight when the peer dies can crash the
process. Loaded first, qi is sound. So where qi is installed it is loaded here, just before
pinocchio, and only by what needs pinocchio: ``import nao_lab`` and ``nao-lab --help`` load
neither. The NAOqi adapter imports qi through :func:`nao_lab.naoqi.qi_sdk.load_qi`, which
gives the install hint when it is missing.
"""

from __future__ import annotations

import importlib.util

if importlib.util.find_spec("qi") is not None:
    import qi  # noqa: F401 - loaded before coal, see above

import pinocchio as pin

__all__ = ["pin"]
