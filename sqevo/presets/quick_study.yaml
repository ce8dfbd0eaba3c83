# The quick study: the paper's question (MAP-Elites vs AME, superquadrics vs CPPN) at a size a
# two-core machine runs in under an hour with `python -m sqevo.study preset=quick_study`:
# all four variants, 5 replicates each, in the flat arena, 2,000 designs a run, 20 simulated
# seconds a design (the paper: 20 replicates, both arenas, 10,000 designs, 20 minutes).
# Five replicates is the smallest n at which a two-sided Mann-Whitney test can reach p < 0.01
# (the paper's p < 0.001 needs seven). Measured: 49 minutes and 2.8 GB on 2 cores, 2026-12-18;
# 20 minutes on a faster machine of that kind, 2026-12-24 (experiments/quick_study/README.md).
# `python -m sqevo.train preset=quick_study` is one run of it.
budget: 2000
sim:
  duration: 20.0
study:
  envs: [flat]
  replicates: 5
