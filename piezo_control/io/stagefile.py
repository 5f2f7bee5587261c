"""The stage-model file: one versioned JSON format for an identified (or given) stage model.

:func:`write_stage_model` and :meth:`piezo_control.identification.IdentificationResult.to_json`
write it; ``piezo-control identify --json FIT.json`` writes a *design file*
(:mod:`piezo_control.design`) whose ``fit`` is this object and whose ``model`` its
``params``. Wherever a stage-model file is read, a design file is accepted too (its
``fit``; without one, its ``model`` with no uncertainty): :func:`read_stage_model`,
:meth:`~piezo_control.identification.IdentificationResult.from_json`,
:meth:`piezo_control.Design.load` (a stage-model file there is a design of that model),
and every command's ``--design``, ``--model``, ``--stage`` and earlier ``--params-json`` /
``--model-json`` (which also accept a flat object of the seven parameters).

Format, version 1
-----------------
A JSON object (strict JSON: no ``NaN``/``Infinity``) with these keys:

``format``, ``version``
    ``"piezo_control.stage_model"`` and ``1``.
``params``
    The seven Bouc-Wen parameters ``M, B, K, P, alpha, beta, gamma`` of (1)–(2) (units
    of :class:`~piezo_control.BoucWenParams`).
``offset``, ``h0``
    Sensor offset and initial hysteresis state, µm.
``free``
    The fitted names, **in the order of the rows and columns** of ``covariance`` and
    ``correlation`` (names of ``M, ..., gamma, offset, h0``).
``fixed``
    Names held fixed -> value.
``bounds``
    Search bounds of the fitted names, ``name -> [low, high]``.
``stderr``
    Standard errors of the fitted names; ``null`` means not identifiable (infinite).
``covariance``, ``correlation``
    ``len(free) x len(free)`` matrices (lists of rows) in physical units. ``null`` stands for
    a non-finite entry: on the diagonal of ``covariance`` an infinite variance, elsewhere
    "undefined" (``NaN``).
``mse``, ``rmse``, ``rmse_train``
    Objective (3) on the training samples, µm², and its square root, µm (``rmse_train`` is
    ``rmse``, named for symmetry with the validation).
``validation``
    ``null``, or ``{"t0", "t1", "samples", "rmse"}``: the window held out of the fit and
    the model's RMSE on it, µm (``t1`` is ``null`` for a window open to the end).
``data``
    Provenance, or ``null``: ``file`` (the record's file name, or ``null`` for arrays),
    ``sha256`` with ``sha256_of`` (``"file"``: of the file's bytes; ``"arrays"``: of the
    little-endian float64 bytes of ``t``, then ``u``, then ``y``), ``samples`` (the samples
    given to :func:`~piezo_control.identification.identify`), ``dt`` (s), ``t_start``, ``t_stop``
    (s, first and last sample).
``warnings``
    Messages about the record (e.g. it does not start at rest).
``method``, ``success``, ``status``, ``converged``, ``message``, ``nfev``, ``nit``,
``ndata``, ``dt``, ``elapsed``, ``at_bounds``, ``uncertainty``, ``degenerate``,
``preprocess``
    The fit's outcome, as the attributes of
    :class:`~piezo_control.identification.IdentificationResult` (``ndata``: training samples).

Every field is checked when the file is read (:func:`decode`): a wrong type, a missing or
unknown key, an unknown parameter name, a name both free and fixed, a free name without
search bounds, a matrix of another shape than ``free``, a negative variance or a
covariance block (of the identifiable names) that is not symmetric positive
semi-definite is refused with one message naming the file and the field. Files are read
by :func:`piezo_control.io.userfile.read_json` (regular files only, size and nesting limits,
strict JSON).

Numbers are written with Python's shortest round-trip ``repr``, so reading a file gives
back the very same floats. A file written for a bare parameter set (no fit) has
``free = []``, every parameter in ``fixed``, empty matrices and ``method = null``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from ..model.params import BoucWenParams

__all__ = ["FORMAT", "VERSION", "StageModel", "read_stage_model", "write_stage_model",
           "encode", "decode", "is_stage_model", "load_json", "json_ready", "bare",
           "stage_object", "COVARIANCE_RTOL"]

#: The ``format`` field of a stage-model file.
FORMAT = "piezo_control.stage_model"
#: The ``format`` field of a design file (:mod:`piezo_control.design`), which holds a
#: stage-model object as its ``fit``.
DESIGN_FORMAT = "piezo_control.design"
#: The design-file version this toolbox writes (and the highest it reads).
DESIGN_VERSION = 1
#: The version this module writes (and the highest it reads).
VERSION = 1
_PARAMS = ("M", "B", "K", "P", "alpha", "beta", "gamma")


def json_ready(v):
    """``v`` with every non-finite float replaced by ``None`` (recursively), JSON-ready."""
    if isinstance(v, dict):
        return {k: json_ready(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [json_ready(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def is_stage_model(data) -> bool:
    """Whether the decoded JSON ``data`` claims to be a stage-model file."""
    return isinstance(data, dict) and data.get("format") == FORMAT


@dataclass
class StageModel:
    """The content of a stage-model file (see the module notes for each field).

    Attributes
    ----------
    params : BoucWenParams
    offset, h0 : float
    free : tuple of str
        Order of the rows and columns of ``covariance`` and ``correlation``.
    fixed, bounds, stderr : dict
    covariance, correlation : ndarray, shape (len(free), len(free))
    rmse : float
        Training RMSE, µm (``nan`` when absent).
    validation, data : dict or None
    fit : dict
        Everything else of the file (method, status, ...), as read.
    """

    params: BoucWenParams
    offset: float = 0.0
    h0: float = 0.0
    free: tuple = ()
    fixed: dict = field(default_factory=dict)
    bounds: dict = field(default_factory=dict)
    stderr: dict = field(default_factory=dict)
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    correlation: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    rmse: float = math.nan
    validation: dict | None = None
    data: dict | None = None
    fit: dict = field(default_factory=dict)

    @property
    def has_uncertainty(self) -> bool:
        """True when some parameter was fitted (a covariance is available)."""
        return len(self.free) > 0


def encode(fields: dict) -> dict:
    """The JSON-ready stage-model object of ``fields`` (module notes; non-finite -> null).

    ``fields`` holds the keys of the format (``params`` as a ``dict`` or
    :class:`~piezo_control.BoucWenParams`, matrices as arrays); ``format`` and ``version``
    are added first.
    """
    out = {"format": FORMAT, "version": VERSION}
    out.update(fields)
    if isinstance(out.get("params"), BoucWenParams):
        out["params"] = out["params"].as_dict()
    return json_ready(out)


_NAMES = _PARAMS + ("offset", "h0")
_KNOWN = ("format", "version", "params", "offset", "h0", "free", "fixed", "bounds", "stderr",
          "covariance", "correlation", "mse", "rmse", "rmse_train", "validation", "data",
          "warnings", "method", "success", "status", "converged", "message", "nfev", "nit",
          "ndata", "dt", "elapsed", "at_bounds", "uncertainty", "degenerate", "preprocess")
#: Relative tolerance of the symmetry and positive semi-definiteness of ``covariance``
#: (on the matrix scaled to unit diagonal).
COVARIANCE_RTOL = 1e-8


def _matrix(rows, p, name, path):
    from .userfile import FileError, number

    if rows is None:
        rows = []
    if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
        raise FileError(f"{path}: `{name}` must be a {p}x{p} matrix (a list of rows, the "
                        "order of `free`)")
    if len(rows) != p or any(len(r) != p for r in rows):
        shape = (len(rows), len(rows[0]) if rows and len({len(r) for r in rows}) == 1
                 else "ragged") if rows else (0, 0)
        raise FileError(f"{path}: `{name}` must be a {p}x{p} matrix (the order of `free`), "
                        f"got shape {shape}")
    a = np.zeros((p, p))
    for i, row in enumerate(rows):
        for j, v in enumerate(row):
            a[i, j] = math.nan if v is None else number(v, f"{path}: `{name}`[{i}][{j}]",
                                                       infinite=False)
    return a


def _check_covariance(cov, free, path):
    """``cov`` (null diagonal already infinite) must be a covariance: non-negative variances,
    and on the identifiable names (finite variance) a finite, symmetric, positive
    semi-definite block within :data:`COVARIANCE_RTOL`."""
    from .userfile import FileError

    d = np.diag(cov)
    for i, v in enumerate(d):
        if v < 0:
            raise FileError(f"{path}: `covariance`: the variance of {free[i]!r} is negative "
                            f"({v!r}); not a covariance matrix")
    ok = np.flatnonzero(np.isfinite(d))
    block = cov[np.ix_(ok, ok)]
    if not np.all(np.isfinite(block)):
        i, j = (int(k) for k in np.argwhere(~np.isfinite(block))[0])
        raise FileError(f"{path}: `covariance`: the entry ({free[ok[i]]}, {free[ok[j]]}) of "
                        "two identifiable names (finite variances) is null")
    if not ok.size:
        return
    s = np.sqrt(np.diag(block))
    s[s == 0] = 1.0
    scaled = block / np.outer(s, s)
    asym = np.abs(scaled - scaled.T)
    if asym.max() > COVARIANCE_RTOL * max(1.0, np.abs(scaled).max()):
        i, j = (int(k) for k in np.unravel_index(np.argmax(asym), asym.shape))
        raise FileError(f"{path}: `covariance` is not symmetric (entries ({free[ok[i]]}, "
                        f"{free[ok[j]]}) and ({free[ok[j]]}, {free[ok[i]]}) differ)")
    low = float(np.linalg.eigvalsh(0.5 * (scaled + scaled.T)).min())
    if low < -COVARIANCE_RTOL * max(1.0, float(np.abs(scaled).max())) * ok.size:
        raise FileError(f"{path}: `covariance` is not positive semi-definite (smallest "
                        f"eigenvalue of the correlation-scaled matrix {low:.3g}); not a "
                        "covariance matrix")


def _names(v, where, *, unique=True):
    from .userfile import FileError, _kind, text

    if not isinstance(v, list):
        raise FileError(f"{where} must be an array of parameter names, got {_kind(v)}")
    out = []
    for i, x in enumerate(v):
        x = text(x, f"{where}[{i}]")
        if x not in _NAMES:
            raise FileError(f"{where}[{i}]: unknown parameter {x!r} (names: "
                            f"{', '.join(_NAMES)})"[:300])
        if unique and x in out:
            raise FileError(f"{where}: {x!r} is given twice")
        out.append(x)
    return tuple(out)


def _mapping(v, where, value):
    """A JSON object of parameter names -> ``value(x, where_k)``."""
    from .userfile import FileError, section

    if v is None:
        return {}
    section(v, where, optional=_NAMES)
    if not isinstance(v, dict):  # pragma: no cover - section refuses it
        raise FileError(f"{where} must be a JSON object")
    return {k: value(x, f"{where}.{k}") for k, x in v.items()}


def _opt_number(v, where, default=math.nan, *, minimum=None):
    from .userfile import FileError, number

    if v is None:
        return default
    x = number(v, where, infinite=False)
    if minimum is not None and x < minimum:
        raise FileError(f"{where} must be >= {minimum:g}, got {v!r}")
    return x


def _count(v, where):
    from .userfile import FileError

    if v is None:
        return 0
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise FileError(f"{where} must be a non-negative integer, got {v!r}"[:200])
    return v


def _flag(v, where, default):
    from .userfile import FileError

    if v is None:
        return default
    if not isinstance(v, bool):
        raise FileError(f"{where} must be true or false, got {v!r}"[:200])
    return v


def _check_fit_fields(data, path):
    """The outcome fields of a fit (``method`` ... ``uncertainty``): types only."""
    from .userfile import FileError, section, text

    for k in ("method", "status", "message"):
        text(data.get(k), f"{path}: {k}", allow_null=True)
    for k in ("success", "converged", "degenerate"):
        _flag(data.get(k), f"{path}: {k}", True)
    pre = data.get("preprocess")
    if pre is not None and not isinstance(pre, dict):
        raise FileError(f"{path}: preprocess must be null or an object (what identify "
                        "cropped, decimated and held out)")
    for k in ("nfev", "nit", "ndata"):
        _count(data.get(k), f"{path}: {k}")
    for k in ("mse", "rmse", "rmse_train", "dt", "elapsed"):
        _opt_number(data.get(k), f"{path}: {k}", minimum=0.0)
    warnings = data.get("warnings")
    if warnings is not None:
        if not isinstance(warnings, list):
            raise FileError(f"{path}: warnings must be an array of strings")
        for i, w in enumerate(warnings):
            text(w, f"{path}: warnings[{i}]")
    if data.get("at_bounds") is not None:
        _names(data["at_bounds"], f"{path}: at_bounds", unique=False)
    unc = data.get("uncertainty")
    if unc is not None:
        section(unc, f"{path}: uncertainty",
                optional=("s2", "rho1", "inflation", "n_eff", "correlation_lag",
                          "correlation_time", "condition", "singular", "dof", "yscale"))
        for k, v in unc.items():
            if k == "singular":
                _names(v, f"{path}: uncertainty.singular", unique=False)
            else:
                _opt_number(v, f"{path}: uncertainty.{k}")
    v = data.get("validation")
    if v is not None:
        section(v, f"{path}: validation", required=("t0", "t1", "samples", "rmse"))
        _opt_number(v["t0"], f"{path}: validation.t0", default=None)
        _opt_number(v["t1"], f"{path}: validation.t1", default=None)
        _count(v["samples"], f"{path}: validation.samples")
        _opt_number(v["rmse"], f"{path}: validation.rmse", minimum=0.0)
    d = data.get("data")
    if d is not None:
        section(d, f"{path}: data", optional=("file", "sha256", "sha256_of", "samples", "dt",
                                               "t_start", "t_stop"))
        for k in ("file", "sha256", "sha256_of"):
            text(d.get(k), f"{path}: data.{k}", allow_null=True)
        _count(d.get("samples"), f"{path}: data.samples")
        for k in ("dt", "t_start", "t_stop"):
            _opt_number(d.get(k), f"{path}: data.{k}")


def decode(data, path="<stage model>") -> StageModel:
    """The :class:`StageModel` of a decoded stage-model object ``data`` (errors name ``path``).

    Every field is checked (module notes): its type, no missing or unknown keys, finite
    numbers, ``free``/``fixed``/``bounds``/``stderr`` naming known parameters (no name both
    free and fixed), search bounds ``[low, high]`` with ``low < high`` for every free name,
    matrices of the shape of ``free``, and a covariance with non-negative variances whose
    block of identifiable names is symmetric and positive semi-definite (within
    :data:`COVARIANCE_RTOL`).

    Raises
    ------
    ValueError
        (a :class:`~piezo_control.io.userfile.FileError`) If ``data`` is not a stage model of a
        version this module reads, or a field is malformed; the message names ``path`` and
        the field.
    """
    from .userfile import FileError, number, section

    if not is_stage_model(data):
        raise FileError(f"{path}: not a stage-model file (expected \"format\": {FORMAT!r})")
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= VERSION:
        raise FileError(f"{path}: unsupported stage-model version {version!r} (this "
                        f"piezo_control reads versions 1 to {VERSION})")
    section(data, path, required=("format", "version", "params"), optional=_KNOWN)
    raw = data["params"]
    if not isinstance(raw, dict):
        raise FileError(f"{path}: `params` must be a JSON object of M, B, K, P, alpha, beta, "
                        "gamma")
    values = {k: number(v, f"{path}: params.{k}", infinite=False) if k in _PARAMS else v
              for k, v in raw.items() if k != "modes"}
    if "modes" in raw:
        values["modes"] = model_modes(raw, f"{path}: params")
    try:
        params = BoucWenParams.from_dict(values)
    except (TypeError, ValueError) as exc:
        raise FileError(f"{path}: `params`: {exc}") from None
    free = () if data.get("free") is None else _names(data["free"], f"{path}: free")
    p = len(free)
    fixed = _mapping(data.get("fixed"), f"{path}: fixed",
                     lambda v, w: number(v, w, infinite=False))
    both = [k for k in free if k in fixed]
    if both:
        raise FileError(f"{path}: fixed: {', '.join(map(repr, both))} also in `free`")

    def pair(v, where):
        if not isinstance(v, list) or len(v) != 2:
            raise FileError(f"{where} must be [low, high], got {v!r}"[:200])
        lo, hi = (number(x, where, infinite=False) for x in v)
        if not lo < hi:
            raise FileError(f"{where} must have low < high, got {v!r}"[:200])
        return lo, hi

    bounds = _mapping(data.get("bounds"), f"{path}: bounds", pair)
    missing = [k for k in free if k not in bounds]
    if missing:
        raise FileError(f"{path}: bounds: missing the search bounds of the free "
                        f"parameter(s) {', '.join(map(repr, missing))}")
    stderr = _mapping(data.get("stderr"), f"{path}: stderr",
                      lambda v, w: math.inf if v is None else number(v, w, infinite=False))
    neg = [k for k, v in stderr.items() if v < 0]
    if neg:
        raise FileError(f"{path}: stderr.{neg[0]} must be >= 0, got {stderr[neg[0]]!r}")
    cov = _matrix(data.get("covariance"), p, "covariance", path)
    diag = np.isnan(np.diag(cov)).copy()
    cov[np.arange(p)[diag], np.arange(p)[diag]] = math.inf  # null variance = infinite
    _check_covariance(cov, free, path)
    corr = _matrix(data.get("correlation"), p, "correlation", path)
    _check_fit_fields(data, path)
    validation = data.get("validation")
    if isinstance(validation, dict):
        validation = dict(validation)
        if validation.get("t1", 0.0) is None:  # an open window: to the end of the record
            validation["t1"] = math.inf
        if validation.get("rmse", 0.0) is None:
            validation["rmse"] = math.nan
    known = {"format", "version", "params", "offset", "h0", "free", "fixed", "bounds",
             "stderr", "covariance", "correlation", "rmse", "validation", "data"}
    return StageModel(
        params=params, offset=_opt_number(data.get("offset"), f"{path}: offset", 0.0),
        h0=_opt_number(data.get("h0"), f"{path}: h0", 0.0),
        free=free, fixed=fixed, bounds=bounds, stderr=stderr, covariance=cov,
        correlation=corr, rmse=_opt_number(data.get("rmse"), f"{path}: rmse"),
        validation=validation, data=data.get("data"),
        fit={k: v for k, v in data.items() if k not in known})


def bare(params, *, offset=0.0, h0=0.0, data=None) -> dict:
    """The stage-model object of a bare parameter set (no fit: ``free = []``)."""
    from .._validate import real

    return encode({
        "params": params, "offset": real("`offset`", offset), "h0": real("`h0`", h0),
        "free": [], "fixed": {k: getattr(params, k) for k in _PARAMS}, "bounds": {},
        "stderr": {}, "covariance": [],
        "correlation": [], "mse": None, "rmse": None, "rmse_train": None,
        "validation": None, "data": data, "warnings": [], "method": None})


def model_modes(model, where) -> tuple:
    """The ``modes`` of a decoded ``params``/``model`` object (a list of ``{freq, zeta,
    gain}``; absent: none), as :class:`~piezo_control.Mode`; errors name ``where``."""
    from ..model.params import Mode
    from . import userfile as uf

    raw = model.get("modes", [])
    if not isinstance(raw, list):
        raise uf.FileError(f"{where}.modes must be an array of {{freq, zeta, gain}}")
    out = []
    for i, m in enumerate(raw):
        m = uf.section(m, f"{where}.modes[{i}]", required=("freq", "zeta", "gain"))
        try:
            out.append(Mode(**{k: uf.number(m[k], f"{where}.modes[{i}].{k}", infinite=False)
                               for k in ("freq", "zeta", "gain")}))
        except (TypeError, ValueError) as exc:
            raise uf.FileError(f"{where}.modes[{i}]: {exc}") from None
    return tuple(out)


def check_design_version(version, path):
    """Refuse a design-file ``version`` this toolbox does not read (the message names
    ``path``)."""
    from .userfile import FileError

    if isinstance(version, bool) or not isinstance(version, int) or \
            not 1 <= version <= DESIGN_VERSION:
        raise FileError(f"{path}: design-file version {version!r} is not one this "
                        f"piezo_control reads (1 to {DESIGN_VERSION})")


def stage_object(data, path="<stage model>") -> dict:
    """The stage-model object of a decoded stage-model *or design* file ``data``.

    A design file (format :data:`DESIGN_FORMAT`, :mod:`piezo_control.design`) gives its
    ``fit`` (the identification its model comes from), or, without one, the bare
    stage-model object of its ``model``; only those parts are read here (the whole design
    file is checked by :meth:`piezo_control.Design.load`). Errors name ``path`` and the
    field.
    """
    from . import userfile as uf

    if not (isinstance(data, dict) and data.get("format") == DESIGN_FORMAT):
        return data
    check_design_version(data.get("version"), path)
    fit = data.get("fit")
    if fit is not None:
        if not isinstance(fit, dict):
            raise uf.FileError(f"{path}: fit must be null or a stage-model object")
        return fit
    model = uf.section(data.get("model"), f"{path}: model", required=_PARAMS,
                       optional=("modes",))
    values = {k: uf.number(model[k], f"{path}: model.{k}", infinite=False) for k in _PARAMS}
    try:
        return bare(BoucWenParams(**values, modes=model_modes(model, f"{path}: model")))
    except (TypeError, ValueError) as exc:
        raise uf.FileError(f"{path}: model: {exc}") from None


def read_stage_model(path) -> StageModel:
    """Read a stage-model file.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    StageModel
        ``.params`` is the :class:`~piezo_control.BoucWenParams`; ``.covariance``,
        ``.free`` (its order) and ``.stderr`` the uncertainty, when the file has one
        (``.has_uncertainty``). For the whole fit, use
        :meth:`piezo_control.identification.IdentificationResult.from_json`.

    Raises
    ------
    OSError
        If the file cannot be read.
    ValueError
        If it is not UTF-8 JSON, not a stage-model file, of a newer version, or malformed
        (the message names the file).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from piezo_control import PZS001
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "stage.json"
    >>> _ = write_stage_model(path, PZS001, offset=-1.5)
    >>> m = read_stage_model(path)
    >>> m.params == PZS001, m.offset, m.has_uncertainty
    (True, -1.5, False)
    """
    name = os.fspath(path)
    return decode(stage_object(load_json(path), name), name)


def load_json(path):
    """The decoded JSON of the user's file ``path``, through
    :func:`piezo_control.io.userfile.read_json` (a regular file of reasonable size holding
    strict, moderately nested UTF-8 JSON; errors name the file)."""
    from .userfile import read_json

    return read_json(path, "stage-model file")


def write_stage_model(path, result_or_params, *, offset=0.0, h0=0.0, data=None):
    """Write a stage-model file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The file (its folder must exist). It is replaced only once the complete new text
        is written (temporary file and :func:`os.replace`).
    result_or_params : IdentificationResult or BoucWenParams
        A fit (everything it knows is written: :meth:`IdentificationResult.to_dict`), or a
        bare parameter set (no uncertainty).
    offset, h0 : float, optional
        Sensor offset and initial hysteresis state of a bare parameter set, µm.
    data : dict, optional
        Provenance of the data (module notes), replacing the result's.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    TypeError
        If ``result_or_params`` is neither.
    OSError
        If the folder does not exist or is not writable.
    """
    from ._atomic import atomic_write_text

    if isinstance(result_or_params, BoucWenParams):
        obj = bare(result_or_params, offset=offset, h0=h0, data=data)
    elif hasattr(result_or_params, "to_dict") and hasattr(result_or_params, "covar"):
        obj = result_or_params.to_dict()
        if data is not None:
            obj["data"] = json_ready(data)
    else:
        raise TypeError(f"`result_or_params` must be an IdentificationResult or a "
                        f"BoucWenParams, got {type(result_or_params).__name__}")
    text = json.dumps(obj, indent=2, allow_nan=False) + "\n"
    return atomic_write_text(path, text)
