env: flat
encoding: dual_cppn
algo: mapelites
seed: 4
budget: 2000
out: /tmp/qs/runs
cache_dir: ~/.cache/sqevo/jax
grid:
  size: 11
  voxel_size: 0.025
  head_size:
  - 3
  - 3
  - 2
  max_components: 8
  component_radius:
  - 1.5
  - 0.5
  - 1.0
  - 0.5
sq:
  size_min: 0.05
  size_max: 1.5
  rst_min: -2.0
  rst_max: 2.0
  uv_min: 0.1
  uv_max: 4.0
  init_uv:
  - 0.2
  - 1.0
  - 2.0
  init_uv_noise: 0.05
  init_size_min: 0.5
  init_size_max: 1.0
  init_height_min: 0.3
  init_height_max: 1.0
  init_rst_noise: 0.05
  mutation_rate: 0.25
  sigma_size: 0.1
  sigma_rst: 0.1
  sigma_uv: 0.2
cppn:
  max_nodes: 24
  max_conns: 64
  init_hidden: 2
  init_weight_std: 1.0
  weight_max: 3.0
  bias_max: 3.0
  p_add_node: 0.1
  p_remove_node: 0.05
  p_add_conn: 0.2
  p_remove_conn: 0.1
  p_change_conn: 0.1
  weight_rate: 0.3
  weight_sigma: 0.3
  bias_rate: 0.3
  bias_sigma: 0.3
  activations:
  - sin
  - gaussian
  - sigmoid
  - tanh
  - abs
  - identity
  - relu
  inputs:
  - x
  - y
  - z
  - d
  - bias
control:
  eps_c: 0.1
  eps_a: 0.1
  c0: 1.0
  creativity: 0.0
  harmony: 0.0
  causeaware: 0.0
  sense: 1.0
  damping: 1.0e-05
  clip_model: 0.1
  clip_controller: 0.1
  clip_bias: 0.05
  extended_model: true
  pinv_reg: 1.0e-07
  param_bound: 10.0
  input_bound: 1.0
  noise: 0.05
  period: 0.05
sim:
  duration: 20.0
  dt: 0.01
  batch_sizes:
  - 4
  - 16
  - 64
  - 256
  - 1024
  - 4096
  solver_iterations: 100
  ls_iterations: 50
  solver_tolerance: 1.0e-08
  solver_first_pass: 0
  solver_tail: 0.05
  solver_fixed_iterations: false
  component_buckets: []
  max_contacts: 0
  mjx_impl: jax
  warp_graph: warp
  warp_contacts: 48
  warp_rows: 256
  unstable_speed: 100.0
  trajectory_every: 1.0
  backend: auto
  threads: 0
  streams: 1
  dispatch_thread: false
  devices: all
robot:
  voxel_mass: 0.004
  wheel_mass: 0.05
  wheel_max_speed: 12.0
  wheel_kv: 0.05
  wheel_torque: 0.3
  limb_length: 3.0
  limb_radius: 0.3
  limb_mass: 0.03
  limb_range: 1.2
  limb_kp: 1.0
  limb_kv: 0.05
  limb_torque: 0.5
  castor_mass: 0.01
  castor_friction: 0.02
  sensor_mass: 0.005
  sensor_range: 1.0
  armature: 0.005
  damping: 0.001
  lock_kp: 2.0
  friction: 1.0
arena:
  size: 4.0
  tiles: 16
  start_flat:
  - 0.125
  - 0.125
  start_cracks:
  - -1.625
  - -1.625
  hfield_cells: 64
  crack_count: 10
  crack_depth: 0.03
  crack_width: 1
  crack_seed: 2026
evo:
  population_size: 100
  tournament_size: 4
  queue_size: 100
  archive_bins:
  - 8
  - 6
  - 8
  - 12
  - 6
  - 6
  archive_low:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.5
  - 0.5
  archive_high:
  - 8.0
  - 12.0
  - 8.0
  - 1.0
  - 1.0
  - 1.0
  archive_capacity: 0
  insert_unstable: false
  overlap: true
  checkpoint_every: 500
  checkpoint_minutes: 5.0
  checkpoints_kept: 2
  export_elites: 100
  plots: true
  progress_every: 10.0
dist:
  coordinator: ''
  num_processes: 1
  process_id: 0
