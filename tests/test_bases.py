"""Basis vectors: orthogonality on [-1, 1] with each basis's weight, recursions against
numpy.polynomial, and the number of terms moving Cf as the reproduction table says."""

import json
import os

import numpy as np
import pytest

import jaxvcs
from jaxvcs.control.bases import basis

M = 19


def gram(name, x, w):
    psi = np.asarray(basis(name, x, M))          # (M, len(x))
    return (psi * w) @ psi.T


def test_legendre_orthogonal_with_weight_one():
    x, w = np.polynomial.legendre.leggauss(40)
    g = gram("legendre", x, w)
    np.testing.assert_allclose(g, np.diag(2.0 / (2 * np.arange(M) + 1)), atol=1e-13)


def test_chebyshev_orthogonal_with_weight_one_over_sqrt():
    x, w = np.polynomial.chebyshev.chebgauss(40)    # weight 1 / sqrt(1 - x^2)
    g = gram("chebyshev", x, w)
    expect = np.diag(np.r_[np.pi, np.full(M - 1, np.pi / 2)])
    np.testing.assert_allclose(g, expect, atol=1e-12)


def test_fourier_orthogonal_with_weight_one():
    x = np.linspace(-1, 1, 4001)[:-1]              # periodic trapezoid rule: exact here
    w = np.full_like(x, 2.0 / x.size)
    g = gram("fourier", x, w)
    expect = np.diag(np.r_[2.0, np.ones(M - 1)])
    np.testing.assert_allclose(g, expect, atol=1e-12)


@pytest.mark.parametrize("name, vander", [("legendre", np.polynomial.legendre.legvander),
                                          ("chebyshev", np.polynomial.chebyshev.chebvander)])
def test_recursion_matches_numpy_polynomial(name, vander):
    x = np.linspace(-1, 1, 57)
    np.testing.assert_allclose(np.asarray(basis(name, x, M)).T, vander(x, M - 1), atol=1e-12)


def test_unknown_basis_and_bad_size_are_refused():
    with pytest.raises(ValueError, match="basis 'bessel'"):
        basis("bessel", 0.3, 5)
    with pytest.raises(ValueError, match="n_terms = 0"):
        basis("legendre", 0.3, 0)


@pytest.mark.slow
def test_terms_11_to_19_change_cf_as_the_reproduction_table_reports():
    path = os.path.join(os.path.dirname(__file__), "..", "results", "reproduction.json")
    with open(path) as f:
        table = json.load(f)["cases"]
    cf = {}
    for m in (11, 19):
        cfg = jaxvcs.Config(controller="legendre", n_terms=m, record="summary")
        cf[m] = float(jaxvcs.rollout(jaxvcs.paper_params(cfg), cfg).cf)
    np.testing.assert_allclose(cf[11], table["sim2_legendre"]["cf"], rtol=1e-8)
    np.testing.assert_allclose(cf[19], table["sim2_terms_19"]["cf"], rtol=1e-8)
    assert abs(cf[19] / cf[11] - 1) < 1e-2   # the paper's "more terms change nothing"
