import jaxhoist  # noqa: F401  (enables float64 before any test imports jax.numpy)
