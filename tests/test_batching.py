"""The layout of a batch (`jaxhoist.batching`): uniform batched leaves become shared."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxhoist as jh
from jaxhoist import batch, batching

CFG = jh.SolverConfig(t_end=0.5, record_every=20)
IS_NONE = lambda a: a is None


def axes_of(tree_axes) -> dict:
    """``{field: axis}`` of the leaves of an in_axes tree of `HoistParams` or `DriveDeviation`."""
    flat = jax.tree_util.tree_flatten_with_path(tree_axes, is_leaf=IS_NONE)[0]
    return {path[-1].name: axis for path, axis in flat}


def copies(tree, B: int):
    """``B`` copies of every leaf of ``tree`` along a new leading axis."""
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + jnp.shape(x)), tree)


def test_share_uniform_unbatches_the_leaves_the_designs_agree_on(paper_params):
    m = jnp.array([18e3, 20e3, 22e3])
    params = jax.vmap(lambda x: paper_params.replace(m_c=x))(m)  # jax.vmap batches every leaf
    dev = jh.DriveDeviation.paper(xi=5e-4)
    pa, da, B = batching.batch_axes(params, dev)
    assert set(jax.tree_util.tree_leaves(pa)) == {0}
    p, d, pa2, da2 = batching.share_uniform(params, dev, pa, da, B)
    varied = {k for k, v in axes_of(pa2).items() if v is not None}
    assert varied == {"m_c"}, axes_of(pa2)
    assert all(a is None for a in jax.tree_util.tree_leaves(da2, is_leaf=IS_NONE))
    np.testing.assert_array_equal(np.asarray(p.m_c), np.asarray(m))
    for name in ("Qa", "rho", "r1", "R", "g"):
        np.testing.assert_array_equal(np.asarray(getattr(p, name)), np.asarray(getattr(paper_params, name)))
    for a, b in zip(jax.tree_util.tree_leaves(d), jax.tree_util.tree_leaves(dev), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_share_uniform_compares_bits_and_keeps_one_batched_leaf(paper_params):
    # 0.0 and -0.0 compare equal but are different values: the leaf stays batched.
    lobes = jnp.array([1.0, 2.0])
    signed = jax.vmap(lambda a: jh.DriveDeviation(kappa_s=1e-3, lobes=lobes, alpha=a * jnp.ones(2), xi=0.0))(
        jnp.array([0.0, -0.0])
    )
    pa, da, B = batching.batch_axes(paper_params, signed)
    _, _, _, da2 = batching.share_uniform(paper_params, signed, pa, da, B)
    assert axes_of(da2)["alpha"] == 0
    # Two copies of one design, parameters and deviations alike: a deviation field keeps its
    # axis (the designs then share the parameters: one factorisation).
    params, devs = copies(paper_params, 2), copies(jh.DriveDeviation.paper(xi=5e-4), 2)
    pa, da, B = batching.batch_axes(params, devs)
    _, _, pa2, da2 = batching.share_uniform(params, devs, pa, da, B)
    assert all(a is None for a in jax.tree_util.tree_leaves(pa2, is_leaf=IS_NONE))
    assert [k for k, v in axes_of(da2).items() if v is not None] == ["xi"]


def test_a_sweep_shares_what_its_designs_agree_on(paper_params, paper_profile):
    # The parameters passed as copies of one design: the sweep runs the deviation sweep's
    # program (shared factors), so its results are those of unbatched parameters bit for bit.
    devs = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(jnp.array([2e-4, 6e-4, 1e-3]))
    pl = batch.plan(copies(paper_params, 3), paper_profile, devs, CFG, None, None)
    assert all(a is None for a in jax.tree_util.tree_leaves(pl.p_axes, is_leaf=IS_NONE))
    shared = jh.sweep(copies(paper_params, 3), paper_profile, devs, CFG)
    ref = jh.sweep(paper_params, paper_profile, devs, CFG)
    for name, a, b in zip(ref._fields, shared, ref, strict=True):
        if b is not None:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    # One design of the batch equals its single run (to round-off: shared factors, dense load).
    one = jh.simulate(paper_params, paper_profile, jh.DriveDeviation.paper(xi=6e-4), CFG)
    np.testing.assert_allclose(
        np.asarray(shared.tension_bottom[1]), np.asarray(one.tension_bottom), rtol=1e-10, atol=1e-6
    )
