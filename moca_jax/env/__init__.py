"""moca_jax.env"""
