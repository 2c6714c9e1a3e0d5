"""Global assembly: the scaled-basis route equals element-by-element quadrature and scatter."""

import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist.assembly import Layout, assemble, assemble_reference


@pytest.mark.parametrize("formulation", ["paper", "consistent"])
@pytest.mark.parametrize("k,n", [(1, 1), (2, 5), (3, 8)])
def test_scaled_basis_equals_reference_assembly(k, n, formulation):
    p = jh.HoistParams.paper(n_ropes=k)
    rng = np.random.default_rng(k * 10 + n)
    for _ in range(3):
        l, v, a = rng.uniform(30, 1600), rng.uniform(-20, 20), rng.uniform(-2, 2)
        fast = assemble(p, l, v, a, n, formulation=formulation)
        ref = assemble_reference(p, l, v, a, n, formulation)
        for name in "MCK":
            A, B = np.asarray(getattr(fast, name).dense()), np.asarray(getattr(ref, name).dense())
            assert np.abs(A - B).max() <= 1e-14 * np.abs(B).max(), name
        np.testing.assert_allclose(
            np.asarray(fast.F), np.asarray(ref.F), rtol=0, atol=1e-14 * float(np.abs(ref.F).max())
        )


def test_block_structure_and_layout():
    p = jh.HoistParams.paper()
    lay = Layout(2, 3)
    s = assemble(p, 400.0, 5.0, 0.0, 3)
    M = np.asarray(s.M.dense())
    assert M.shape == (lay.size, lay.size)
    # Ropes are not coupled to each other or to the conveyance in M, C, K (only via constraints).
    assert np.all(M[: lay.per_rope, lay.per_rope : 2 * lay.per_rope] == 0)
    # Total rope mass: 1^T M_uu 1 = rho l for each rope.
    ones = np.zeros(lay.size)
    ones[lay.u(0, np.arange(lay.nodes))] = 1.0
    np.testing.assert_allclose(ones @ M @ ones, 11.5 * 400.0, rtol=1e-13)


def test_element_form_products_and_node_sums_match_dense():
    # Blocks keep the rope matrices as element matrices; the product and the load assembly use
    # static slices instead of scatter-adds: compare with the dense matrix and np.add.at.
    from jaxhoist.assembly import element_dofs, sum_to_nodes

    p = jh.HoistParams.paper()
    for n in (1, 2, 5):
        s = assemble(p, 700.0, 8.0, 0.3, n)
        x = np.random.default_rng(n).normal(size=Layout(2, n).size)
        for name in "MCK":
            B = getattr(s, name)
            np.testing.assert_allclose(
                np.asarray(B @ x),
                np.asarray(B.dense()) @ x,
                rtol=1e-13,
                atol=1e-13 * np.abs(np.asarray(B.dense()) @ x).max(),
            )
        el = np.random.default_rng(7).normal(size=(2, n, 6))
        ref = np.zeros((2, 2 * (2 * n + 1)))
        for i in range(2):
            np.add.at(ref[i], element_dofs(n), el[i])
        np.testing.assert_allclose(np.asarray(sum_to_nodes(el)), ref, rtol=1e-15, atol=1e-15)


def test_stacked_load_matches_dense_products():
    # The stacked [C | K] element blocks of a single run's load: one gather, one product per
    # element, one product with the 0/1 assembly matrix; compare with the dense matrices.
    from jaxhoist.assembly import assembly_matrix, element_dofs, stacked_load, stacked_load_matrix

    p = jh.HoistParams.paper()
    for n in (1, 2, 5):
        s = assemble(p, 700.0, 8.0, 0.3, n)
        lay = Layout(2, n)
        rng = np.random.default_rng(n)
        V, Q = rng.normal(size=(2, lay.k, lay.per_rope))
        got = np.asarray(stacked_load(stacked_load_matrix(s.C, s.K), V, Q))
        Cd, Kd = np.asarray(s.C.rope_dense()), np.asarray(s.K.rope_dense())
        ref = np.einsum("kij,kj->ki", Cd, V) + np.einsum("kij,kj->ki", Kd, Q)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13 * np.abs(ref).max())
        A = assembly_matrix(n)
        assert A.shape == (6 * n, lay.per_rope) and set(np.unique(A)) == {0.0, 1.0}
        # Each element entry lands on exactly one node; corner nodes receive two elements.
        np.testing.assert_array_equal(A.sum(axis=1), 1.0)
        np.testing.assert_array_equal(A.sum(axis=0), np.bincount(element_dofs(n).ravel(), minlength=lay.per_rope))
