"""moca_jax.agent"""
