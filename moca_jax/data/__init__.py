"""moca_jax.data"""
