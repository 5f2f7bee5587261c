"""Collection rules for the whole test run (``tests/`` and the package's doctests)."""

import importlib.util

# The numba backend of the batch engine is optional (the ``fast`` extra; the ``test`` extra
# installs it so both backends are tested). Without numba its module cannot be imported,
# so its doctests are not collected; the numpy backend is tested either way.
collect_ignore = []
if importlib.util.find_spec("numba") is None:
    collect_ignore += [f"piezo_control/engine/{m}.py"
                       for m in ("_batch_numba", "_batch_sensed", "_batch_kernel", "_batch_built")]
