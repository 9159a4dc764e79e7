"""moca_jax.models"""
