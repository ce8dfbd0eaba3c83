"""sqevo: JAX-vectorised evolution of diverse, functional robot designs on MuJoCo MJX.

Subpackages: ``genome`` (padded genomes and mutation), ``encoders`` (genome -> morphology),
``control`` (homeokinetic controller); ``config`` holds every setting.
"""

__version__ = "0.1.0"
