seed: 1
train_seed: ${seed}
experiment_name: ablation_modules
scale_name: small
sweep: null
paths:
  runs: runs
  cache: ${paths.runs}/cache
report:
  baseline: uniform
  sections:
  - dataset
  metrics:
  - ne
  - os
  - sr
  - spl
  - ndtw
  - sdtw
  paired:
  - sr
  - spl
  labels: {}
  paper_source: tab:module_abl (R2R Val-Unseen)
  paper:
    r2r_style:
      uniform:
        ne: 5.89
        os: 51.7
        sr: 47.3
        spl: 43.9
      AMR:
        ne: 5.5
        os: 57.9
        sr: 50.9
        spl: 46.1
      AMR + CF:
        ne: 5.01
        os: 63.5
        sr: 56.3
        spl: 50.5
  claims:
  - claim: AMR > uniform on SR
    row: AMR
    than: uniform
    metric: sr
    sections: null
  - claim: AMR > uniform on SPL
    row: AMR
    than: uniform
    metric: spl
    sections: null
  - claim: 'corrective fine-tuning helps AMR: AMR + CF > AMR on SR'
    row: AMR + CF
    than: AMR
    metric: sr
    sections: null
  - claim: AMR + CF > uniform on SR
    row: AMR + CF
    than: uniform
    metric: sr
    sections: null
  - claim: AMR + CF < uniform on NE
    row: AMR + CF
    than: uniform
    metric: ne
    sections: null
  figure: null
task:
  name: pipeline
  baseline: uniform
  rows:
    uniform:
    - memory=uniform
    AMR:
    - memory=amr
    uniform + CF:
    - memory=uniform
    - correction=trust_region
    AMR + CF:
    - memory=amr
    - correction=trust_region
simulator:
  name: houses
  seed: ${seed}
  num_train_scenes: 50
  num_val_unseen_scenes: 6
  min_rooms: 3
  max_rooms: 8
  resolution: 64
  hfov: 90.0
  camera_height: 1.25
  forward_step: 0.25
  turn_angle: 15.0
  max_steps: 500
  success_distance: 3.0
  agent_radius: 0.18
  grid_resolution: 0.05
  forward_noise: 0.0
  turn_noise: 0.0
  max_depth: 10.0
  scene_cache_size: 8
  render_observations: true
dataset:
  name: r2r_style
  seed: ${seed}
  invalid: error
  num_episodes:
    train: 1000
    val_seen: 50
    val_unseen: 100
  min_length: 7.0
  max_length: 15.0
  reverse: false
  success_distance: 3.0
  waypoint_spacing: 2.0
  goals_per_start: 20
  max_starts_per_episode: 50
encoder:
  name: tiny_clip
  image_size: ${simulator.resolution}
  patch_size: 16
  hidden_size: 128
  num_layers: 3
  num_heads: 4
  embed_dim: 128
  vocab_size: 1000
  max_text_length: 48
  seed: ${seed}
  batch_size: 256
  device: cpu
  depth_weight: 1.0
  depth_cells: 2
  pretrain:
    frames_per_scene: 100
    val_frames_per_scene: 40
    min_object_fraction: 0.01
    max_objects: 3
    epochs: 10
    batch_size: 128
    lr: 0.001
    weight_decay: 0.05
    num_threads: 2
memory:
  name: amr
  k: 8
  lambda_r: 0.5
  w_v: 0.5
  eps: 1.0e-06
  pool_size: null
  recent_window: 4
policy:
  name: vlm
  pretrained: base:vlm_small_contrast_05
  vocabulary: symbols
  pool: 2
  history: 32
  instruction_position: before
  max_instruction_tokens: 512
  instruction_loss: 0.0
  history_dropout: 0.0
  instruction_contrast: 0.0
  packing: true
  vision_init: encoder
  image_size: 64
  patch_size: 16
  vision_hidden: 128
  vision_layers: 2
  vision_heads: 4
  text_hidden: 192
  text_layers: 3
  text_heads: 4
  text_kv_heads: 2
  tokenizer_vocab_size: 1000
  image_mean:
  - 0.5
  - 0.5
  - 0.5
  image_std:
  - 0.5
  - 0.5
  - 0.5
  dtype: float32
  device: auto
  seed: ${train_seed}
expert:
  name: shortest_path
  goal_radius: 0.5
  waypoint_radius: 0.75
  waypoint_spacing: 2.0
  forward_step: ${simulator.forward_step}
  turn_angle: ${simulator.turn_angle}
  heading_tolerance: 30.0
correction:
  name: none
logger:
  name: wandb
  project: decovln
  mode: offline
  save_dir: ${paths.runs}
  group: ${experiment_name}
  job_type: ${task.name}
  run_name: null
trainer:
  accelerator: auto
  devices: 1
  num_nodes: 1
  strategy: auto
  precision: 32-true
  max_epochs: 1
  max_steps: -1
  gradient_clip_val: 1.0
  accumulate_grad_batches: 1
  log_every_n_steps: 10
  enable_progress_bar: true
collect:
  split: train
  num_episodes: null
  num_envs: 4
  num_workers: 2
  forward_noise: 0.05
  turn_noise: 2.0
  only_successful: true
  noise: 0.1
  noise_length: 3
sft:
  optim:
    lr_lm: 0.001
    lr_vision: 0.00025
    freeze_vision: true
    weight_decay: 0.01
    warmup_ratio: 0.05
    min_lr_ratio: 0.1
  data:
    batch_size: 16
    num_workers: 0
    augment: true
  inflection_weight: 3.2
  val_fraction: 0.1
  select_episodes: 100
  sample_stride: 4
  sequence_batch_size: 2
  resume: true
eval:
  split: val_unseen
  num_episodes: null
  shard: 0/1
  num_envs: 4
  num_workers: 2
  maps: 4
  video: mp4
  step_limit_factor: 3.0
  action_steps: null
  ablate: null
  checkpoint: null
ecf:
  split: train
  budget: 1000
  round_episodes: 32
  max_pairs_per_episode: 20
  num_envs: 4
  num_workers: 2
  forward_noise: 0.0
  turn_noise: 0.0
  stats_tau: 3.0
  stats_on_path_tolerance: 0.0
  mix:
    replay: 0.5
    vlqa: 0.25
  vlqa_frames_per_scene: 20
  probe_samples: 64
  trainer:
    max_epochs: 1
  optim: ${sft.optim}
  lr_scale: 0.25
  data:
    batch_size: ${sft.data.batch_size}
    num_workers: 0
    augment: true
  resume: true
serve:
  host: 127.0.0.1
  port: 8765
  token: ${oc.env:DECOVLN_SERVE_TOKEN,null}
  max_sessions: 4
  max_connections: 16
  hello_timeout_s: 10.0
  max_queue_frames: 64
  max_message_bytes: 2097152
  idle_timeout_s: 60.0
  max_image_pixels: 65536
  max_session_bytes: 268435456
  max_bytes: 536870912
  transport_queue: 32
  prepare: true
  checkpoint: null
  encode_frames: true
robot:
  server: inprocess
  token: ${serve.token}
  split: val_unseen
  episode_index: 0
  num_episodes: 1
  instruction_wav: null
  camera_hz: 10.0
  control_hz: 20.0
  time_scale: 1.0
  request_at: 0.5
  request_lead: 1.5
  execution: pose
  watchdog_s: 1.0
  max_time_s: 120.0
  image_format: jpeg
  jpeg_quality: 90
  max_outbox_frames: 8
  backoff_initial_s: 0.2
  backoff_max_s: 3.0
  delay_ms: 0.0
  jitter_ms: 0.0
  controller:
    max_linear: 0.5
    max_angular: 1.2
    max_linear_accel: 1.0
    max_angular_accel: 4.0
    position_tolerance: 0.03
    heading_tolerance: 0.03
    k_rho: 4.0
    k_alpha: 8.0
    k_beta: -2.0
    stall_s: 1.0
