"""Deprecated alias of :mod:`piezo_control.controllers.smc` (renamed: this module's name shadowed
python-control's ``control`` inside the package). It will be removed in the next release;
import from :mod:`piezo_control.controllers.smc` or from :mod:`piezo_control` instead.
"""

from __future__ import annotations

import warnings

from .controllers import smc as _smc

__all__ = list(_smc.__all__)


def __getattr__(name):
    if name in _smc.__all__ or name in ("MODEL_KEYS", "CONTROLLER_KEYS"):
        warnings.warn("piezo_control.control is deprecated; use piezo_control.controllers.smc",
                      DeprecationWarning, stacklevel=2)
        return getattr(_smc, name)
    raise AttributeError(f"module 'piezo_control.control' has no attribute {name!r}")
