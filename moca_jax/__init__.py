"""moca-jax: MOCA (factorised perception and policy for interactive instruction following) in JAX/Flax."""

__version__ = "0.1.0"
