"""moca_jax.perception"""
