format: 1
variants:
- me2hk_s
- me2hk_c
- mehk_s
- mehk_c
envs:
- cracks
seeds:
- 0
- 1
- 2
- 3
- 4
overrides:
- budget=2000
- sim.duration=60
- preset=gpu_jax
- sim.mjx_impl=warp
- sim.dt=0.025
- sim.warp_graph=warp
- sim.component_buckets=[8]
- sim.batch_sizes=[2048]
- evo.plots=false
- evo.export_elites=0
runs:
- name: me2hk_s-cracks-s0
  variant: me2hk_s
  env: cracks
  seed: 0
  dir: runs/me2hk_s-cracks-s0
- name: me2hk_c-cracks-s0
  variant: me2hk_c
  env: cracks
  seed: 0
  dir: runs/me2hk_c-cracks-s0
- name: mehk_s-cracks-s0
  variant: mehk_s
  env: cracks
  seed: 0
  dir: runs/mehk_s-cracks-s0
- name: mehk_c-cracks-s0
  variant: mehk_c
  env: cracks
  seed: 0
  dir: runs/mehk_c-cracks-s0
- name: me2hk_s-cracks-s1
  variant: me2hk_s
  env: cracks
  seed: 1
  dir: runs/me2hk_s-cracks-s1
- name: me2hk_c-cracks-s1
  variant: me2hk_c
  env: cracks
  seed: 1
  dir: runs/me2hk_c-cracks-s1
- name: mehk_s-cracks-s1
  variant: mehk_s
  env: cracks
  seed: 1
  dir: runs/mehk_s-cracks-s1
- name: mehk_c-cracks-s1
  variant: mehk_c
  env: cracks
  seed: 1
  dir: runs/mehk_c-cracks-s1
- name: me2hk_s-cracks-s2
  variant: me2hk_s
  env: cracks
  seed: 2
  dir: runs/me2hk_s-cracks-s2
- name: me2hk_c-cracks-s2
  variant: me2hk_c
  env: cracks
  seed: 2
  dir: runs/me2hk_c-cracks-s2
- name: mehk_s-cracks-s2
  variant: mehk_s
  env: cracks
  seed: 2
  dir: runs/mehk_s-cracks-s2
- name: mehk_c-cracks-s2
  variant: mehk_c
  env: cracks
  seed: 2
  dir: runs/mehk_c-cracks-s2
- name: me2hk_s-cracks-s3
  variant: me2hk_s
  env: cracks
  seed: 3
  dir: runs/me2hk_s-cracks-s3
- name: me2hk_c-cracks-s3
  variant: me2hk_c
  env: cracks
  seed: 3
  dir: runs/me2hk_c-cracks-s3
- name: mehk_s-cracks-s3
  variant: mehk_s
  env: cracks
  seed: 3
  dir: runs/mehk_s-cracks-s3
- name: mehk_c-cracks-s3
  variant: mehk_c
  env: cracks
  seed: 3
  dir: runs/mehk_c-cracks-s3
- name: me2hk_s-cracks-s4
  variant: me2hk_s
  env: cracks
  seed: 4
  dir: runs/me2hk_s-cracks-s4
- name: me2hk_c-cracks-s4
  variant: me2hk_c
  env: cracks
  seed: 4
  dir: runs/me2hk_c-cracks-s4
- name: mehk_s-cracks-s4
  variant: mehk_s
  env: cracks
  seed: 4
  dir: runs/mehk_s-cracks-s4
- name: mehk_c-cracks-s4
  variant: mehk_c
  env: cracks
  seed: 4
  dir: runs/mehk_c-cracks-s4
