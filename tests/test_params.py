"""Parameter sets: Table 1 values, validation messages, derived quantities."""

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, BoucWenParams, DesignWarning

TABLE_1 = {  # paper, Table 1 (Thorlabs PZS001), typed in from the paper
    "M": 0.0059,
    "B": 0.2336,
    "K": 58.8796,
    "P": 0.0184,
    "alpha": 0.5724,
    "beta": 0.0087,
    "gamma": 0.1137,
}
FIELDS = tuple(TABLE_1)
ETSMC_FIELDS = ("c1", "Ks", "sigma", "mu", "L")


# ---------------------------------------------------------------------------
# Table 1 and the paper's controller settings
# ---------------------------------------------------------------------------
def test_pzs001_is_table_1_exactly():
    assert [f.name for f in dataclasses.fields(BoucWenParams)] == list(FIELDS)
    for name, value in TABLE_1.items():
        got = getattr(PZS001, name)
        assert type(got) is float
        assert got == value, name
    assert PZS001.as_dict() == TABLE_1


def test_etsmc_defaults_are_the_papers_settings():
    s = ETSMC()
    assert (s.c1, s.Ks, s.sigma, s.mu, s.L) == (0.5, 8.0, 0.1, 0.1, 10.0)
    assert s.c == (0.5, 1.0)
    assert s.as_dict() == {"c1": 0.5, "Ks": 8.0, "sigma": 0.1, "mu": 0.1, "L": 10.0,
                           "law": "paper", "rule": "paper"}
    with pytest.raises(ValueError, match="ETSMC.law"):
        ETSMC(law="nope")
    with pytest.raises(ValueError, match="ETSMC.rule"):
        ETSMC(rule=3)


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PZS001.M = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        ETSMC().Ks = 1.0


# ---------------------------------------------------------------------------
# Derived quantities against closed forms
# ---------------------------------------------------------------------------
def test_derived_quantities_pzs001():
    M, B, K, P, a, b, g = (TABLE_1[n] for n in FIELDS)
    # characteristic polynomial M s^2 + B s + K: poles -zeta wn +- j wn sqrt(1 - zeta^2)
    poles = np.roots([M, B, K])
    wn = abs(poles[0])
    zeta = -poles[0].real / wn
    assert PZS001.natural_frequency == pytest.approx(wn, rel=1e-13)
    assert PZS001.damping_ratio == pytest.approx(zeta, rel=1e-12)
    assert PZS001.natural_frequency == pytest.approx(99.89791, abs=1e-5)  # DESIGN: ~99.9 rad/s
    assert PZS001.damping_ratio == pytest.approx(0.198168, abs=1e-6)  # DESIGN: ~0.198
    assert PZS001.g1 == pytest.approx(K * P / M, rel=1e-15)
    assert PZS001.g1 == pytest.approx(183.62452, abs=1e-5)
    assert PZS001.has_bounded_hysteresis
    assert PZS001.hysteresis_bound == pytest.approx(a * P / (b + g), rel=1e-15)
    assert PZS001.hysteresis_bound == pytest.approx(0.0860471, abs=1e-7)
    A = np.array(PZS001.state_matrix())
    np.testing.assert_allclose(A, [[0.0, 1.0], [-K / M, -B / M]], rtol=1e-15)
    # the eigenvalues of the state matrix are the mechanical poles
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(poles),
                               rtol=1e-12)


@pytest.mark.parametrize("M, B, K", [(2.0, 0.0, 8.0), (1.0, 3.0, 1.0), (0.5, 2.0, 2.0)])
def test_derived_quantities_other_sets(M, B, K):
    p = BoucWenParams(M=M, B=B, K=K, P=0.5, alpha=0.3, beta=0.2, gamma=0.1)
    assert p.natural_frequency == pytest.approx(math.sqrt(K / M), rel=1e-15)
    assert p.damping_ratio == pytest.approx(B / (2 * math.sqrt(K * M)), rel=1e-15)
    assert p.g1 == pytest.approx(K * 0.5 / M, rel=1e-15)
    assert p.hysteresis_bound == pytest.approx(0.3 * 0.5 / 0.3, rel=1e-15)


@pytest.mark.parametrize("alpha, beta, gamma", [
    (0.5, -0.01, 0.2),   # beta < 0: the lower edge is not invariant
    (0.5, 0.1, -0.1),    # beta + gamma = 0
    (0.5, 0.0, 0.0),
    (-0.5, 0.1, 0.1),    # alpha < 0
])
def test_hysteresis_bound_refused_where_it_does_not_apply(alpha, beta, gamma):
    p = PZS001.replace(alpha=alpha, beta=beta, gamma=gamma)
    assert not p.has_bounded_hysteresis
    with pytest.raises(ValueError, match="z0"):
        _ = p.hysteresis_bound


def test_hysteresis_bound_applies_with_softening_gamma():
    p = PZS001.replace(beta=0.2, gamma=-0.1)
    assert p.has_bounded_hysteresis
    assert p.hysteresis_bound == pytest.approx(PZS001.alpha * PZS001.P / 0.1, rel=1e-15)


def test_etsmc_derived():
    s = ETSMC(c1=2.0, Ks=3.0, sigma=0.5, mu=0.2, L=4.0)
    assert s.c_norm == pytest.approx(math.sqrt(5.0), rel=1e-15)
    assert s.trigger_threshold == pytest.approx(0.5 * 0.2 / (4.0 * math.sqrt(5.0)), rel=1e-15)
    assert ETSMC().trigger_threshold == pytest.approx(0.01 / (10 * math.sqrt(1.25)), rel=1e-15)


# ---------------------------------------------------------------------------
# Validation: every field, non-finite / wrong type / out of range
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_boucwen_non_finite(field, bad):
    with pytest.raises(ValueError, match=rf"BoucWenParams\.{field}\b.*finite"):
        BoucWenParams(**{**TABLE_1, field: bad})


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("bad", ["1.0", None, 1 + 0j, True, [1.0], np.array([1.0])])
def test_boucwen_wrong_type(field, bad):
    with pytest.raises(TypeError, match=rf"BoucWenParams\.{field}\b"):
        BoucWenParams(**{**TABLE_1, field: bad})


@pytest.mark.parametrize("field, bad", [
    ("M", 0.0), ("M", -1e-3), ("K", 0.0), ("K", -58.0), ("P", 0.0), ("P", -0.0184),
    ("B", -1e-12), ("B", -0.2336),
])
def test_boucwen_out_of_range(field, bad):
    with pytest.raises(ValueError, match=rf"BoucWenParams\.{field}\b"):
        BoucWenParams(**{**TABLE_1, field: bad})


def test_boucwen_accepts_boundary_and_real_types():
    p = BoucWenParams(**{**TABLE_1, "B": 0.0})
    assert p.B == 0.0
    # alpha, beta, gamma only need to be finite (shape coefficients)
    q = BoucWenParams(**{**TABLE_1, "alpha": -1.0, "beta": -2.0, "gamma": -3.0})
    assert (q.alpha, q.beta, q.gamma) == (-1.0, -2.0, -3.0)
    # numpy and Fraction reals are accepted and stored as float
    r = BoucWenParams(M=np.float64(0.5), B=np.float32(0.25), K=3, P=Fraction(1, 4),
                      alpha=np.int64(1), beta=0.1, gamma=0.2)
    assert all(type(getattr(r, n)) is float for n in FIELDS)
    assert (r.M, r.B, r.K, r.P, r.alpha) == (0.5, 0.25, 3.0, 0.25, 1.0)


def test_boucwen_replace_and_dict_roundtrip_validate():
    assert PZS001.replace(K=60.0).K == 60.0
    assert PZS001.replace(K=60.0).M == TABLE_1["M"]
    with pytest.raises(ValueError, match=r"BoucWenParams\.K"):
        PZS001.replace(K=-1.0)
    assert BoucWenParams.from_dict(PZS001.as_dict()) == PZS001
    with pytest.raises(ValueError, match="gamma"):
        BoucWenParams.from_dict({k: v for k, v in TABLE_1.items() if k != "gamma"})
    with pytest.raises(ValueError, match="delta"):
        BoucWenParams.from_dict({**TABLE_1, "delta": 1.0})
    with pytest.raises(TypeError):
        BoucWenParams(**TABLE_1, delta=1.0)


VALID_ETSMC = {"c1": 0.5, "Ks": 8.0, "sigma": 0.1, "mu": 0.1, "L": 10.0}


@pytest.mark.parametrize("field", ETSMC_FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_etsmc_non_finite(field, bad):
    with pytest.raises(ValueError, match=rf"ETSMC\.{field}\b.*finite"):
        ETSMC(**{**VALID_ETSMC, field: bad})


@pytest.mark.parametrize("field", ETSMC_FIELDS)
@pytest.mark.parametrize("bad", ["0.5", None, 2j, False, (0.5,)])
def test_etsmc_wrong_type(field, bad):
    with pytest.raises(TypeError, match=rf"ETSMC\.{field}\b"):
        ETSMC(**{**VALID_ETSMC, field: bad})


@pytest.mark.parametrize("field, bad", [
    ("c1", 0.0), ("c1", -0.5), ("Ks", 0.0), ("Ks", -8.0), ("mu", 0.0), ("mu", -0.1),
    ("L", 0.0), ("L", -10.0), ("sigma", 0.0), ("sigma", 1.0), ("sigma", -0.1), ("sigma", 1.5),
])
def test_etsmc_out_of_range(field, bad):
    with pytest.raises(ValueError, match=rf"ETSMC\.{field}\b"):
        ETSMC(**{**VALID_ETSMC, field: bad})


@pytest.mark.parametrize("Ks, mu", [(0.1, 0.1), (0.05, 0.1)])
def test_etsmc_violating_16_warns_but_constructs(Ks, mu):
    with pytest.warns(DesignWarning, match=r"Ks.*mu|\(16\)") as rec:
        s = ETSMC(Ks=Ks, mu=mu)
    assert (s.Ks, s.mu) == (Ks, mu)
    # the warning points at the caller, not at the dataclass machinery
    assert rec[0].filename == __file__


def test_etsmc_satisfying_16_is_silent():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ETSMC(Ks=0.2, mu=0.1)
        ETSMC().replace(Ks=1.0)


def test_design_warning_from_replace_points_at_the_caller():
    import warnings as _w

    with _w.catch_warnings(record=True) as caught:
        _w.simplefilter("always")
        ETSMC().replace(Ks=0.01)
    assert len(caught) == 1 and caught[0].filename == __file__
