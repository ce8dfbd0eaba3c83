format: 1
variants:
- me2hk_s
- me2hk_c
- mehk_s
- mehk_c
envs:
- flat
- cracks
seeds:
- 0
- 1
- 2
- 3
- 4
- 5
- 6
- 7
- 8
- 9
- 10
- 11
- 12
- 13
- 14
- 15
- 16
- 17
- 18
- 19
overrides:
- budget=300
- sim.duration=60
- preset=gpu_jax
- sim.mjx_impl=warp
- sim.dt=0.025
- sim.warp_graph=warp
- sim.component_buckets=[8]
- sim.batch_sizes=[8192]
- evo.plots=false
- evo.export_elites=0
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
- name: me2hk_s-flat-s5
  variant: me2hk_s
  env: flat
  seed: 5
  dir: runs/me2hk_s-flat-s5
- name: me2hk_c-flat-s5
  variant: me2hk_c
  env: flat
  seed: 5
  dir: runs/me2hk_c-flat-s5
- name: mehk_s-flat-s5
  variant: mehk_s
  env: flat
  seed: 5
  dir: runs/mehk_s-flat-s5
- name: mehk_c-flat-s5
  variant: mehk_c
  env: flat
  seed: 5
  dir: runs/mehk_c-flat-s5
- name: me2hk_s-flat-s6
  variant: me2hk_s
  env: flat
  seed: 6
  dir: runs/me2hk_s-flat-s6
- name: me2hk_c-flat-s6
  variant: me2hk_c
  env: flat
  seed: 6
  dir: runs/me2hk_c-flat-s6
- name: mehk_s-flat-s6
  variant: mehk_s
  env: flat
  seed: 6
  dir: runs/mehk_s-flat-s6
- name: mehk_c-flat-s6
  variant: mehk_c
  env: flat
  seed: 6
  dir: runs/mehk_c-flat-s6
- name: me2hk_s-flat-s7
  variant: me2hk_s
  env: flat
  seed: 7
  dir: runs/me2hk_s-flat-s7
- name: me2hk_c-flat-s7
  variant: me2hk_c
  env: flat
  seed: 7
  dir: runs/me2hk_c-flat-s7
- name: mehk_s-flat-s7
  variant: mehk_s
  env: flat
  seed: 7
  dir: runs/mehk_s-flat-s7
- name: mehk_c-flat-s7
  variant: mehk_c
  env: flat
  seed: 7
  dir: runs/mehk_c-flat-s7
- name: me2hk_s-flat-s8
  variant: me2hk_s
  env: flat
  seed: 8
  dir: runs/me2hk_s-flat-s8
- name: me2hk_c-flat-s8
  variant: me2hk_c
  env: flat
  seed: 8
  dir: runs/me2hk_c-flat-s8
- name: mehk_s-flat-s8
  variant: mehk_s
  env: flat
  seed: 8
  dir: runs/mehk_s-flat-s8
- name: mehk_c-flat-s8
  variant: mehk_c
  env: flat
  seed: 8
  dir: runs/mehk_c-flat-s8
- name: me2hk_s-flat-s9
  variant: me2hk_s
  env: flat
  seed: 9
  dir: runs/me2hk_s-flat-s9
- name: me2hk_c-flat-s9
  variant: me2hk_c
  env: flat
  seed: 9
  dir: runs/me2hk_c-flat-s9
- name: mehk_s-flat-s9
  variant: mehk_s
  env: flat
  seed: 9
  dir: runs/mehk_s-flat-s9
- name: mehk_c-flat-s9
  variant: mehk_c
  env: flat
  seed: 9
  dir: runs/mehk_c-flat-s9
- name: me2hk_s-flat-s10
  variant: me2hk_s
  env: flat
  seed: 10
  dir: runs/me2hk_s-flat-s10
- name: me2hk_c-flat-s10
  variant: me2hk_c
  env: flat
  seed: 10
  dir: runs/me2hk_c-flat-s10
- name: mehk_s-flat-s10
  variant: mehk_s
  env: flat
  seed: 10
  dir: runs/mehk_s-flat-s10
- name: mehk_c-flat-s10
  variant: mehk_c
  env: flat
  seed: 10
  dir: runs/mehk_c-flat-s10
- name: me2hk_s-flat-s11
  variant: me2hk_s
  env: flat
  seed: 11
  dir: runs/me2hk_s-flat-s11
- name: me2hk_c-flat-s11
  variant: me2hk_c
  env: flat
  seed: 11
  dir: runs/me2hk_c-flat-s11
- name: mehk_s-flat-s11
  variant: mehk_s
  env: flat
  seed: 11
  dir: runs/mehk_s-flat-s11
- name: mehk_c-flat-s11
  variant: mehk_c
  env: flat
  seed: 11
  dir: runs/mehk_c-flat-s11
- name: me2hk_s-flat-s12
  variant: me2hk_s
  env: flat
  seed: 12
  dir: runs/me2hk_s-flat-s12
- name: me2hk_c-flat-s12
  variant: me2hk_c
  env: flat
  seed: 12
  dir: runs/me2hk_c-flat-s12
- name: mehk_s-flat-s12
  variant: mehk_s
  env: flat
  seed: 12
  dir: runs/mehk_s-flat-s12
- name: mehk_c-flat-s12
  variant: mehk_c
  env: flat
  seed: 12
  dir: runs/mehk_c-flat-s12
- name: me2hk_s-flat-s13
  variant: me2hk_s
  env: flat
  seed: 13
  dir: runs/me2hk_s-flat-s13
- name: me2hk_c-flat-s13
  variant: me2hk_c
  env: flat
  seed: 13
  dir: runs/me2hk_c-flat-s13
- name: mehk_s-flat-s13
  variant: mehk_s
  env: flat
  seed: 13
  dir: runs/mehk_s-flat-s13
- name: mehk_c-flat-s13
  variant: mehk_c
  env: flat
  seed: 13
  dir: runs/mehk_c-flat-s13
- name: me2hk_s-flat-s14
  variant: me2hk_s
  env: flat
  seed: 14
  dir: runs/me2hk_s-flat-s14
- name: me2hk_c-flat-s14
  variant: me2hk_c
  env: flat
  seed: 14
  dir: runs/me2hk_c-flat-s14
- name: mehk_s-flat-s14
  variant: mehk_s
  env: flat
  seed: 14
  dir: runs/mehk_s-flat-s14
- name: mehk_c-flat-s14
  variant: mehk_c
  env: flat
  seed: 14
  dir: runs/mehk_c-flat-s14
- name: me2hk_s-flat-s15
  variant: me2hk_s
  env: flat
  seed: 15
  dir: runs/me2hk_s-flat-s15
- name: me2hk_c-flat-s15
  variant: me2hk_c
  env: flat
  seed: 15
  dir: runs/me2hk_c-flat-s15
- name: mehk_s-flat-s15
  variant: mehk_s
  env: flat
  seed: 15
  dir: runs/mehk_s-flat-s15
- name: mehk_c-flat-s15
  variant: mehk_c
  env: flat
  seed: 15
  dir: runs/mehk_c-flat-s15
- name: me2hk_s-flat-s16
  variant: me2hk_s
  env: flat
  seed: 16
  dir: runs/me2hk_s-flat-s16
- name: me2hk_c-flat-s16
  variant: me2hk_c
  env: flat
  seed: 16
  dir: runs/me2hk_c-flat-s16
- name: mehk_s-flat-s16
  variant: mehk_s
  env: flat
  seed: 16
  dir: runs/mehk_s-flat-s16
- name: mehk_c-flat-s16
  variant: mehk_c
  env: flat
  seed: 16
  dir: runs/mehk_c-flat-s16
- name: me2hk_s-flat-s17
  variant: me2hk_s
  env: flat
  seed: 17
  dir: runs/me2hk_s-flat-s17
- name: me2hk_c-flat-s17
  variant: me2hk_c
  env: flat
  seed: 17
  dir: runs/me2hk_c-flat-s17
- name: mehk_s-flat-s17
  variant: mehk_s
  env: flat
  seed: 17
  dir: runs/mehk_s-flat-s17
- name: mehk_c-flat-s17
  variant: mehk_c
  env: flat
  seed: 17
  dir: runs/mehk_c-flat-s17
- name: me2hk_s-flat-s18
  variant: me2hk_s
  env: flat
  seed: 18
  dir: runs/me2hk_s-flat-s18
- name: me2hk_c-flat-s18
  variant: me2hk_c
  env: flat
  seed: 18
  dir: runs/me2hk_c-flat-s18
- name: mehk_s-flat-s18
  variant: mehk_s
  env: flat
  seed: 18
  dir: runs/mehk_s-flat-s18
- name: mehk_c-flat-s18
  variant: mehk_c
  env: flat
  seed: 18
  dir: runs/mehk_c-flat-s18
- name: me2hk_s-flat-s19
  variant: me2hk_s
  env: flat
  seed: 19
  dir: runs/me2hk_s-flat-s19
- name: me2hk_c-flat-s19
  variant: me2hk_c
  env: flat
  seed: 19
  dir: runs/me2hk_c-flat-s19
- name: mehk_s-flat-s19
  variant: mehk_s
  env: flat
  seed: 19
  dir: runs/mehk_s-flat-s19
- name: mehk_c-flat-s19
  variant: mehk_c
  env: flat
  seed: 19
  dir: runs/mehk_c-flat-s19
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
- name: me2hk_s-cracks-s5
  variant: me2hk_s
  env: cracks
  seed: 5
  dir: runs/me2hk_s-cracks-s5
- name: me2hk_c-cracks-s5
  variant: me2hk_c
  env: cracks
  seed: 5
  dir: runs/me2hk_c-cracks-s5
- name: mehk_s-cracks-s5
  variant: mehk_s
  env: cracks
  seed: 5
  dir: runs/mehk_s-cracks-s5
- name: mehk_c-cracks-s5
  variant: mehk_c
  env: cracks
  seed: 5
  dir: runs/mehk_c-cracks-s5
- name: me2hk_s-cracks-s6
  variant: me2hk_s
  env: cracks
  seed: 6
  dir: runs/me2hk_s-cracks-s6
- name: me2hk_c-cracks-s6
  variant: me2hk_c
  env: cracks
  seed: 6
  dir: runs/me2hk_c-cracks-s6
- name: mehk_s-cracks-s6
  variant: mehk_s
  env: cracks
  seed: 6
  dir: runs/mehk_s-cracks-s6
- name: mehk_c-cracks-s6
  variant: mehk_c
  env: cracks
  seed: 6
  dir: runs/mehk_c-cracks-s6
- name: me2hk_s-cracks-s7
  variant: me2hk_s
  env: cracks
  seed: 7
  dir: runs/me2hk_s-cracks-s7
- name: me2hk_c-cracks-s7
  variant: me2hk_c
  env: cracks
  seed: 7
  dir: runs/me2hk_c-cracks-s7
- name: mehk_s-cracks-s7
  variant: mehk_s
  env: cracks
  seed: 7
  dir: runs/mehk_s-cracks-s7
- name: mehk_c-cracks-s7
  variant: mehk_c
  env: cracks
  seed: 7
  dir: runs/mehk_c-cracks-s7
- name: me2hk_s-cracks-s8
  variant: me2hk_s
  env: cracks
  seed: 8
  dir: runs/me2hk_s-cracks-s8
- name: me2hk_c-cracks-s8
  variant: me2hk_c
  env: cracks
  seed: 8
  dir: runs/me2hk_c-cracks-s8
- name: mehk_s-cracks-s8
  variant: mehk_s
  env: cracks
  seed: 8
  dir: runs/mehk_s-cracks-s8
- name: mehk_c-cracks-s8
  variant: mehk_c
  env: cracks
  seed: 8
  dir: runs/mehk_c-cracks-s8
- name: me2hk_s-cracks-s9
  variant: me2hk_s
  env: cracks
  seed: 9
  dir: runs/me2hk_s-cracks-s9
- name: me2hk_c-cracks-s9
  variant: me2hk_c
  env: cracks
  seed: 9
  dir: runs/me2hk_c-cracks-s9
- name: mehk_s-cracks-s9
  variant: mehk_s
  env: cracks
  seed: 9
  dir: runs/mehk_s-cracks-s9
- name: mehk_c-cracks-s9
  variant: mehk_c
  env: cracks
  seed: 9
  dir: runs/mehk_c-cracks-s9
- name: me2hk_s-cracks-s10
  variant: me2hk_s
  env: cracks
  seed: 10
  dir: runs/me2hk_s-cracks-s10
- name: me2hk_c-cracks-s10
  variant: me2hk_c
  env: cracks
  seed: 10
  dir: runs/me2hk_c-cracks-s10
- name: mehk_s-cracks-s10
  variant: mehk_s
  env: cracks
  seed: 10
  dir: runs/mehk_s-cracks-s10
- name: mehk_c-cracks-s10
  variant: mehk_c
  env: cracks
  seed: 10
  dir: runs/mehk_c-cracks-s10
- name: me2hk_s-cracks-s11
  variant: me2hk_s
  env: cracks
  seed: 11
  dir: runs/me2hk_s-cracks-s11
- name: me2hk_c-cracks-s11
  variant: me2hk_c
  env: cracks
  seed: 11
  dir: runs/me2hk_c-cracks-s11
- name: mehk_s-cracks-s11
  variant: mehk_s
  env: cracks
  seed: 11
  dir: runs/mehk_s-cracks-s11
- name: mehk_c-cracks-s11
  variant: mehk_c
  env: cracks
  seed: 11
  dir: runs/mehk_c-cracks-s11
- name: me2hk_s-cracks-s12
  variant: me2hk_s
  env: cracks
  seed: 12
  dir: runs/me2hk_s-cracks-s12
- name: me2hk_c-cracks-s12
  variant: me2hk_c
  env: cracks
  seed: 12
  dir: runs/me2hk_c-cracks-s12
- name: mehk_s-cracks-s12
  variant: mehk_s
  env: cracks
  seed: 12
  dir: runs/mehk_s-cracks-s12
- name: mehk_c-cracks-s12
  variant: mehk_c
  env: cracks
  seed: 12
  dir: runs/mehk_c-cracks-s12
- name: me2hk_s-cracks-s13
  variant: me2hk_s
  env: cracks
  seed: 13
  dir: runs/me2hk_s-cracks-s13
- name: me2hk_c-cracks-s13
  variant: me2hk_c
  env: cracks
  seed: 13
  dir: runs/me2hk_c-cracks-s13
- name: mehk_s-cracks-s13
  variant: mehk_s
  env: cracks
  seed: 13
  dir: runs/mehk_s-cracks-s13
- name: mehk_c-cracks-s13
  variant: mehk_c
  env: cracks
  seed: 13
  dir: runs/mehk_c-cracks-s13
- name: me2hk_s-cracks-s14
  variant: me2hk_s
  env: cracks
  seed: 14
  dir: runs/me2hk_s-cracks-s14
- name: me2hk_c-cracks-s14
  variant: me2hk_c
  env: cracks
  seed: 14
  dir: runs/me2hk_c-cracks-s14
- name: mehk_s-cracks-s14
  variant: mehk_s
  env: cracks
  seed: 14
  dir: runs/mehk_s-cracks-s14
- name: mehk_c-cracks-s14
  variant: mehk_c
  env: cracks
  seed: 14
  dir: runs/mehk_c-cracks-s14
- name: me2hk_s-cracks-s15
  variant: me2hk_s
  env: cracks
  seed: 15
  dir: runs/me2hk_s-cracks-s15
- name: me2hk_c-cracks-s15
  variant: me2hk_c
  env: cracks
  seed: 15
  dir: runs/me2hk_c-cracks-s15
- name: mehk_s-cracks-s15
  variant: mehk_s
  env: cracks
  seed: 15
  dir: runs/mehk_s-cracks-s15
- name: mehk_c-cracks-s15
  variant: mehk_c
  env: cracks
  seed: 15
  dir: runs/mehk_c-cracks-s15
- name: me2hk_s-cracks-s16
  variant: me2hk_s
  env: cracks
  seed: 16
  dir: runs/me2hk_s-cracks-s16
- name: me2hk_c-cracks-s16
  variant: me2hk_c
  env: cracks
  seed: 16
  dir: runs/me2hk_c-cracks-s16
- name: mehk_s-cracks-s16
  variant: mehk_s
  env: cracks
  seed: 16
  dir: runs/mehk_s-cracks-s16
- name: mehk_c-cracks-s16
  variant: mehk_c
  env: cracks
  seed: 16
  dir: runs/mehk_c-cracks-s16
- name: me2hk_s-cracks-s17
  variant: me2hk_s
  env: cracks
  seed: 17
  dir: runs/me2hk_s-cracks-s17
- name: me2hk_c-cracks-s17
  variant: me2hk_c
  env: cracks
  seed: 17
  dir: runs/me2hk_c-cracks-s17
- name: mehk_s-cracks-s17
  variant: mehk_s
  env: cracks
  seed: 17
  dir: runs/mehk_s-cracks-s17
- name: mehk_c-cracks-s17
  variant: mehk_c
  env: cracks
  seed: 17
  dir: runs/mehk_c-cracks-s17
- name: me2hk_s-cracks-s18
  variant: me2hk_s
  env: cracks
  seed: 18
  dir: runs/me2hk_s-cracks-s18
- name: me2hk_c-cracks-s18
  variant: me2hk_c
  env: cracks
  seed: 18
  dir: runs/me2hk_c-cracks-s18
- name: mehk_s-cracks-s18
  variant: mehk_s
  env: cracks
  seed: 18
  dir: runs/mehk_s-cracks-s18
- name: mehk_c-cracks-s18
  variant: mehk_c
  env: cracks
  seed: 18
  dir: runs/mehk_c-cracks-s18
- name: me2hk_s-cracks-s19
  variant: me2hk_s
  env: cracks
  seed: 19
  dir: runs/me2hk_s-cracks-s19
- name: me2hk_c-cracks-s19
  variant: me2hk_c
  env: cracks
  seed: 19
  dir: runs/me2hk_c-cracks-s19
- name: mehk_s-cracks-s19
  variant: mehk_s
  env: cracks
  seed: 19
  dir: runs/mehk_s-cracks-s19
- name: mehk_c-cracks-s19
  variant: mehk_c
  env: cracks
  seed: 19
  dir: runs/mehk_c-cracks-s19
