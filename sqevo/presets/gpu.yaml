# The GPU path at the fastest physics that passes the fidelity gate: MuJoCo Warp behind MJX
# (sim.mjx_impl=warp: needs NVIDIA's warp-lang, this package's [warp] extra) at Newton 15 /
# line search 4 and dt 0.025 (two physics steps a 0.05-s control step), in both arenas.
# Measured (benchmarks/RESULTS.md, NVIDIA H200 with a 16-core host, 2026-12-24):
# - speed, closed loop, 8192 random 8-component robots, simulated robot-seconds per second:
#   cracks 43.8k, flat 73.9k (53.9k and 87.8k at 16384); in a real study of 160 runs at the
#   paper's wave (8,000 robots an arena, 60-s evaluations) 52k and 83k. Against the host's 16
#   C cores at their own fastest gated setting (cracks 100 / 50 at dt 0.01: 2.3-2.6k; flat
#   dt 0.025: 5.5k), 17-19x (cracks) and 13.5x (flat) at 8192 robots; against MJX's own engine
#   at the same solver settings (preset=gpu_jax with dt 0.025), 3.2x and 3.7x.
# - the fidelity gate on this GPU, all four checks: passes in both arenas (paths 0.13 m flat,
#   0.18 m cracks, of 0.29 allowed; none newly unstable) and none of 512 random designs per
#   arena flagged unstable within 20 s (the same on Warp's CPU backend, 2026-12-22).
# - the paper's 160-run study projected from that study's loop (host work included): 9.9 h
#   on one H200 (benchmarks/project.py).
# MuJoCo Warp's CUDA-graph mode is sim.warp_graph (default warp: 43.9k on cracks, against
# 38.1k and 34.4k for the two staged modes). A study on a GPU also wants every design in one
# bucket ("sim.component_buckets=[8]") and a batch that holds a wave ("sim.batch_sizes=[8192]"
# for the paper's 80 runs an arena). On a CPU this preset runs Warp's CPU kernels (for tests
# and gates, tens of robot-seconds a second); the C engine's own gated settings are the
# defaults (dt 0.025 on flat).
sim:
  backend: mjx
  mjx_impl: warp
  dt: 0.025
  solver_iterations: 15
  ls_iterations: 4
