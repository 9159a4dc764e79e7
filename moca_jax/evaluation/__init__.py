"""moca_jax.evaluation"""
