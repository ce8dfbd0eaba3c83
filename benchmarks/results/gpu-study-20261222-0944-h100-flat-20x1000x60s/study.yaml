format: 1
variants:
- me2hk_s
- me2hk_c
- mehk_s
- mehk_c
envs:
- flat
seeds:
- 0
- 1
- 2
- 3
- 4
overrides:
- budget=1000
- sim.duration=60
- sim.backend=mjx
- preset=gpu_jax
- sim.component_buckets=[8]
- sim.batch_sizes=[1024,2048]
- sim.dt=0.025
runs:
- name: me2hk_s-flat-s0
  variant: me2hk_s
  env: flat
  seed: 0
  dir: runs/me2hk_s-flat-s0
- name: me2hk_c-flat-s0
  variant: me2hk_c
  env: flat
  seed: 0
  dir: runs/me2hk_c-flat-s0
- name: mehk_s-flat-s0
  variant: mehk_s
  env: flat
  seed: 0
  dir: runs/mehk_s-flat-s0
- name: mehk_c-flat-s0
  variant: mehk_c
  env: flat
  seed: 0
  dir: runs/mehk_c-flat-s0
- name: me2hk_s-flat-s1
  variant: me2hk_s
  env: flat
  seed: 1
  dir: runs/me2hk_s-flat-s1
- name: me2hk_c-flat-s1
  variant: me2hk_c
  env: flat
  seed: 1
  dir: runs/me2hk_c-flat-s1
- name: mehk_s-flat-s1
  variant: mehk_s
  env: flat
  seed: 1
  dir: runs/mehk_s-flat-s1
- name: mehk_c-flat-s1
  variant: mehk_c
  env: flat
  seed: 1
  dir: runs/mehk_c-flat-s1
- name: me2hk_s-flat-s2
  variant: me2hk_s
  env: flat
  seed: 2
  dir: runs/me2hk_s-flat-s2
- name: me2hk_c-flat-s2
  variant: me2hk_c
  env: flat
  seed: 2
  dir: runs/me2hk_c-flat-s2
- name: mehk_s-flat-s2
  variant: mehk_s
  env: flat
  seed: 2
  dir: runs/mehk_s-flat-s2
- name: mehk_c-flat-s2
  variant: mehk_c
  env: flat
  seed: 2
  dir: runs/mehk_c-flat-s2
- name: me2hk_s-flat-s3
  variant: me2hk_s
  env: flat
  seed: 3
  dir: runs/me2hk_s-flat-s3
- name: me2hk_c-flat-s3
  variant: me2hk_c
  env: flat
  seed: 3
  dir: runs/me2hk_c-flat-s3
- name: mehk_s-flat-s3
  variant: mehk_s
  env: flat
  seed: 3
  dir: runs/mehk_s-flat-s3
- name: mehk_c-flat-s3
  variant: mehk_c
  env: flat
  seed: 3
  dir: runs/mehk_c-flat-s3
- name: me2hk_s-flat-s4
  variant: me2hk_s
  env: flat
  seed: 4
  dir: runs/me2hk_s-flat-s4
- name: me2hk_c-flat-s4
  variant: me2hk_c
  env: flat
  seed: 4
  dir: runs/me2hk_c-flat-s4
- name: mehk_s-flat-s4
  variant: mehk_s
  env: flat
  seed: 4
  dir: runs/mehk_s-flat-s4
- name: mehk_c-flat-s4
  variant: mehk_c
  env: flat
  seed: 4
  dir: runs/mehk_c-flat-s4
