"""edagait_jax: biped gait optimization with an Estimation of Distribution Algorithm, in JAX.

After L. Hu, C. Zhou, Z. Sun, "Biped Gait Optimization Using Estimation of Distribution
Algorithm" (PBILc over the joint angles at the key poses of a 7-link planar biped).
"""

__version__ = "0.1.0"
