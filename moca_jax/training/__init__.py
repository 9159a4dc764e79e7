"""moca_jax.training"""
