"""sqevo: JAX-vectorised evolution of diverse, functional robot designs on MuJoCo MJX.

Subpackages: ``genome`` (padded genomes and mutation), ``encoders`` (genome -> morphology),
``control`` (homeokinetic controller), ``sim`` (MJX and MuJoCo C simulation, exploration score),
``evo`` (AME and MAP-Elites, the loop, checkpoints, outputs); ``config`` holds every setting and
``train`` is the main job.

"paper §N" in docstrings is section N of ``docs/paper.md``: what the paper specifies, in our
words, and where in the code each part lives.
"""

__version__ = "0.1.0"
