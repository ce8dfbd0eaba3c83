# MJX's own engine (sim.mjx_impl=jax) on a GPU, for a machine without warp-lang: the
# fastest settings that pass the fidelity gate on it. preset=gpu (MuJoCo Warp) is 3.2-3.7x
# faster in simulated robot-seconds at 8192 robots and needs the [warp] extra (NVIDIA H200,
# 2026-12-24, benchmarks/RESULTS.md). Until then this was preset=gpu.
# Physics for the MJX (GPU) path, faster than the full-contact defaults and gated, at a price
# that is measured, not hidden (benchmarks/RESULTS.md, 2026-12-16):
# - speed, NVIDIA H200, 16384 random 8-component robots: cracks 458k -> 853k robot-steps/s
#   (against the MJX 10/10 baseline; 1.7x the host's 16-core C engine), flat 872k -> 1.08M;
# - fidelity gate on MJX, cracks, NVIDIA H100: passes (tiles 0.31 of 1.75, path 0.10 m of
#   0.29, none newly unstable); flat passed at 15/4 too (MJX run on a CPU, 2026-12-22);
# - price: on MJX cracks 3 of 2048 random 8-component designs (0.15%, castor-heavy) are flagged
#   unstable in 2 s of closed loop, and so score 0, where the defaults (100/50) flag none
#   (MJX run on a CPU, 2026-12-20; 7 at 15/4 with every contact kept, on an H200).
# - against the host's 16 C cores at 15 / 4 and dt 0.025, in simulated robot-seconds per
#   second, NVIDIA H100, 2026-12-22: 1.5x (cracks) and 1.9x (flat) at 8192 robots, 2.2x and
#   2.8x at 16384; on cracks that C setting fails the gate's check at scale, and against the
#   passing one (100 / 50, dt 0.01; another call) the preset is about 2.4x and 3.5x.
# - the gate's check at scale (512 random designs x 20 s, at most 1% unstable; MJX run on a
#   CPU, 2026-12-22): flat 0, cracks 3 (0.6%): passes.
# Faster, measured and left out: sim.dt=0.025 (2.2-2.5x the simulated seconds; passes the
# gate on flat, so `sim.dt=0.025` is the flat arena's override to add, but on cracks it fails
# the check at scale and 2.6% of designs were flagged within 20 s of a real study on an H100),
# the two-pass solve (3-5% flagged within 1 s: rejected), dt 0.05 (15% on flat with the
# two-pass solve: rejected).
# Newton needs more than 10 iterations on MJX's height field (docs/performance.md §7), hence 15.
# The C engine ignores max_contacts; on a CPU this preset only changes the solver iterations.
sim:
  solver_iterations: 15
  ls_iterations: 4
  max_contacts: 24
