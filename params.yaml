profile: tiny
keyframe_ratio: 0.2
data:
  source: simulate
  libero_root: ''
  lerobot_root: ''
  lerobot:
    cameras:
      agentview_rgb: observation.images.image
      eye_in_hand_rgb: observation.images.wrist_image
    states:
      ee_pos: observation.state[0:3]
      ee_ori: observation.state[3:6]
      gripper_states: observation.state[6:8]
    action: action
  raw_root: data/raw
  simulate_stages:
    raw: data/raw
simulate:
  backend: robosuite
  seed: 0
  train_tasks: 9
  eval_tasks: 2
  demos_per_task: 24
  eval_demos_per_task: 5
  image_size: 128
  min_steps: 90
  max_steps: 400
  workers: 2
  cameras:
  - agentview_rgb
  mesh_detail: 0.2
prepare:
  frames: 81
  fps: 16
  height: 64
  width: 64
  camera: agentview_rgb
  flip: rot180
  noop_threshold: 0.0001
  min_steps: 81
  train_suites:
  - libero_90
  eval_suites:
  - libero_10
  - libero_goal
  - libero_object
  - libero_spatial
  heldin_demos: 3
  validation_demos: 3
  on_bad_episode: raise
  compression: 4
  read_timeout_s: 120.0
keyframes:
  selection: rdp
  state_keys:
  - ee_pos
  - joint_states
  - gripper_states
  normalise_states: true
  frame_multiple: 8
  plot_episodes: 3
train_gap:
  model:
    weights: ''
    embedding_size: 16
    hidden_sizes:
    - 16
    - 32
    - 64
    depths:
    - 1
    - 1
    - 1
    layer_type: basic
    head_width: 128
    input_size: 0
    normalise: none
  loop:
    steps: 1000
    epochs: 0.0
    batch_size: 32
    grad_accum: 1
    workers: 0
    prefetch: 2
    optimizer: adam
    lr: 0.0003
    lr_decay_steps: 0
    lr_decay_to: 0.0
    weight_decay: 0.0
    betas:
    - 0.9
    - 0.999
    max_grad_norm: 1.0
    mixed_precision: 'no'
    checkpoint_every: 100
    keep_checkpoints: 2
    log_every: 10
    seed: 0
train_interp:
  model:
    weights: ''
    pyramid_levels: 4
    fusion_pyramid_levels: 4
    specialized_levels: 2
    sub_levels: 3
    filters: 8
    flow_convs:
    - 2
    - 2
    - 2
    flow_filters:
    - 16
    - 32
    - 32
    ssim_weight: 0.2
    unit_range: false
  loop:
    steps: 1000
    epochs: 0.0
    batch_size: 8
    grad_accum: 1
    workers: 0
    prefetch: 2
    optimizer: adam
    lr: 0.0005
    lr_decay_steps: 0
    lr_decay_to: 0.0
    weight_decay: 0.0
    betas:
    - 0.9
    - 0.999
    max_grad_norm: 1.0
    mixed_precision: 'no'
    checkpoint_every: 100
    keep_checkpoints: 2
    log_every: 10
    seed: 0
train_vae:
  model:
    pretrained: ''
    kind: patch
    kl_weight: 1.0e-06
    mse_weight: 1.0
    clip_frames: 1
    block_out_channels:
    - 8
    - 16
    - 16
    - 32
    latent_channels: 16
    layers_per_block: 1
    norm_num_groups: 4
    patch_size: 4
    hidden_channels: 32
    refine_layers: 2
    pca_frames: 512
  loop:
    steps: 400
    epochs: 0.0
    batch_size: 16
    grad_accum: 1
    workers: 0
    prefetch: 2
    optimizer: adamw
    lr: 0.001
    lr_decay_steps: 0
    lr_decay_to: 0.0
    weight_decay: 0.0
    betas:
    - 0.9
    - 0.999
    max_grad_norm: 1.0
    mixed_precision: 'no'
    checkpoint_every: 50
    keep_checkpoints: 2
    log_every: 10
    seed: 0
train_generator:
  model:
    pretrained: ''
    text_encoder: minilm
    max_text_tokens: 32
    num_attention_heads: 4
    attention_head_dim: 32
    num_layers: 4
    time_embed_dim: 64
    patch_size: 4
    patch_size_t: 2
    image_conditioning: repeat
    residual: false
    prediction_type: sample
    train_timesteps:
    - 0
    - 1000
    pure_noise_share: 0.75
    head_channels: 64
    head_kind: conv
    pooled_text: true
    head_layers: 3
    head_film: true
    text_standardise: true
    loss_weighting: x0
    change_weight: 3.0
    ofs_embedding: false
    ema_decay: 0.999
    dropout: 0.0
    text_dropout: 0.1
    mirror_augment: false
    image_noise_mean: -3.0
    image_noise_std: 0.5
    condition_noise: 0.5
    image_dropout: 0.0
    text_prior: 32
    transport: 0
    locator: 0
    locator_weight: 1.0
    path: false
    path_jitter: 0.05
    gradient_checkpointing: false
    lora_rank: 0
    lora_alpha: 0.0
    lora_targets:
    - to_q
    - to_k
    - to_v
    - to_out.0
    lora_base_dtype: float32
  loop:
    steps: 2000
    epochs: 0.0
    batch_size: 8
    grad_accum: 1
    workers: 0
    prefetch: 2
    optimizer: adamw
    lr: 0.001
    lr_decay_steps: 0
    lr_decay_to: 0.0
    weight_decay: 0.0001
    betas:
    - 0.9
    - 0.95
    max_grad_norm: 1.0
    mixed_precision: 'no'
    checkpoint_every: 250
    keep_checkpoints: 2
    log_every: 10
    seed: 0
  latent_cache: memory
rollout:
  max_episodes: 0
  batch_size: 8
  num_inference_steps: 1
  guidance_scale: 1.0
  image_guidance: 1.0
  interp_chunk: 64
  memory_gb: 0.0
  dtype: float32
  vae_tiling: false
  text_encoder_on_cpu: false
  warmup_batches: 1
  seed: 0
report:
  videos_per_suite: 2
  scale: 4
launch:
  processes: 1
  accelerate_config: ''
  machines: 1
  machine_rank: 0
  main_process_ip: ''
  main_process_port: 0
  command: python
weight_deps:
  gap: src/kw/weights.py
  interp: src/kw/weights.py
  vae: src/kw/weights.py
  generator: src/kw/weights.py
