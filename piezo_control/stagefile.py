"""The stage-model file: one versioned JSON format for an identified (or given) stage model.

``piezo-control identify --json FIT.json`` writes it, :func:`read_stage_model` and
:meth:`piezo_control.identify.IdentificationResult.from_json` read it, and every command's
``--params-json`` / ``--model-json`` accepts it (as well as a flat object of the seven
parameters).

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
    given to :func:`~piezo_control.identify.identify`), ``dt`` (s), ``t_start``, ``t_stop``
    (s, first and last sample).
``warnings``
    Messages about the record (e.g. it does not start at rest).
``method``, ``success``, ``status``, ``converged``, ``message``, ``nfev``, ``nit``,
``ndata``, ``dt``, ``elapsed``, ``at_bounds``, ``uncertainty``
    The fit's outcome, as the attributes of
    :class:`~piezo_control.identify.IdentificationResult` (``ndata``: training samples).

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

from .params import BoucWenParams

__all__ = ["FORMAT", "VERSION", "StageModel", "read_stage_model", "write_stage_model",
           "encode", "decode", "is_stage_model", "load_json", "json_ready"]

#: The ``format`` field of a stage-model file.
FORMAT = "piezo_control.stage_model"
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


def _matrix(rows, p, name, path):
    if rows is None:
        rows = []
    a = np.array([[math.nan if v is None else v for v in row] for row in rows], dtype=float)
    a = a.reshape(len(rows), -1) if len(rows) else np.zeros((0, 0))
    if a.shape != (p, p):
        raise ValueError(f"{path}: `{name}` must be a {p}x{p} matrix (the order of `free`), "
                         f"got shape {a.shape}")
    return a


def _float(v, default=math.nan):
    return default if v is None else float(v)


def decode(data, path="<stage model>") -> StageModel:
    """The :class:`StageModel` of a decoded stage-model object ``data`` (errors name ``path``).

    Raises
    ------
    ValueError
        If ``data`` is not a stage model of a version this module reads, or a field is
        malformed.
    """
    if not is_stage_model(data):
        raise ValueError(f"{path}: not a stage-model file (expected \"format\": {FORMAT!r})")
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= VERSION:
        raise ValueError(f"{path}: unsupported stage-model version {version!r} (this "
                         f"piezo_control reads versions 1 to {VERSION})")
    try:
        params = BoucWenParams.from_dict(data.get("params") or {})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: `params`: {exc}") from None
    free = tuple(data.get("free") or ())
    p = len(free)
    cov = _matrix(data.get("covariance"), p, "covariance", path)
    diag = np.isnan(np.diag(cov)).copy()
    cov[np.arange(p)[diag], np.arange(p)[diag]] = math.inf  # null variance = infinite
    corr = _matrix(data.get("correlation"), p, "correlation", path)
    stderr = {n: _float(v, math.inf) for n, v in (data.get("stderr") or {}).items()}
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
        params=params, offset=_float(data.get("offset"), 0.0), h0=_float(data.get("h0"), 0.0),
        free=free, fixed={k: float(v) for k, v in (data.get("fixed") or {}).items()},
        bounds={k: (float(lo), float(hi)) for k, (lo, hi) in (data.get("bounds") or {}).items()},
        stderr=stderr, covariance=cov, correlation=corr, rmse=_float(data.get("rmse")),
        validation=validation, data=data.get("data"),
        fit={k: v for k, v in data.items() if k not in known})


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
        :meth:`piezo_control.identify.IdentificationResult.from_json`.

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
    return decode(load_json(path), os.fspath(path))


def load_json(path):
    """The decoded JSON of the UTF-8 file ``path`` (errors name the file)."""
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{os.fspath(path)}: not a UTF-8 text file (byte {exc.start}); "
                         "expected JSON") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{os.fspath(path)}: not valid JSON ({exc.msg} at line "
                         f"{exc.lineno})") from None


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
    from ._io import atomic_write_text
    from ._validate import real

    if isinstance(result_or_params, BoucWenParams):
        p = result_or_params
        obj = encode({
            "params": p, "offset": real("`offset`", offset), "h0": real("`h0`", h0),
            "free": [], "fixed": p.as_dict(), "bounds": {}, "stderr": {}, "covariance": [],
            "correlation": [], "mse": None, "rmse": None, "rmse_train": None,
            "validation": None, "data": data, "warnings": [], "method": None})
    elif hasattr(result_or_params, "to_dict") and hasattr(result_or_params, "covar"):
        obj = result_or_params.to_dict()
        if data is not None:
            obj["data"] = json_ready(data)
    else:
        raise TypeError(f"`result_or_params` must be an IdentificationResult or a "
                        f"BoucWenParams, got {type(result_or_params).__name__}")
    text = json.dumps(obj, indent=2, allow_nan=False) + "\n"
    return atomic_write_text(path, text)
