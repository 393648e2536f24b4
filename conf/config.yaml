# Composed by hydra into params.yaml (`make params`; `dvc exp run -S key=value` composes it the same way).
# Every default lives here; conf/profile/<name>.yaml overrides what differs. Choose one with -S profile=smoke.
defaults:
  - _self_
  - profile: tiny

profile: base
# Share of each 81-frame episode generated as key frames (paper: 0.1 / 0.2 / 0.4; 1.0 = frame-to-frame).
keyframe_ratio: 0.2

simulate:
  backend: robosuite  # robosuite: physics, minutes (needs the `sim` extra) | procedural: drawings, seconds
  seed: 0
  train_tasks: 6
  eval_tasks: 2
  demos_per_task: 10
  eval_demos_per_task: 10
  image_size: 128
  min_steps: 110
  max_steps: 160
  workers: 2

prepare:
  frames: 81
  fps: 16
  height: 64
  width: 64
  camera: agentview_rgb
  flip: rot180
  noop_threshold: 0.0001
  min_steps: 81
  train_suites: [libero_90]
  eval_suites: [libero_10, libero_goal, libero_object, libero_spatial]
  on_bad_episode: raise
  compression: 4

keyframes:
  selection: rdp  # rdp (the paper) | uniform (the ablation)
  state_keys: [ee_pos, gripper_states]
  normalise_states: true
  frame_multiple: 8
  plot_episodes: 3

# Training stages share one loop (kw.train): `loop` sets steps, batch, optimizer (paper appendix table), precision,
# checkpoints. A killed stage resumes from checkpoints/<stage> when rerun with the same config and data.
train_gap:
  model:  # transformers ResNet; full: ResNet-50 from a local folder (`weights`)
    weights: ""
    embedding_size: 16
    hidden_sizes: [16, 32, 64]
    depths: [1, 1, 1]
    layer_type: basic
    head_width: 128
  loop:
    steps: 1500
    batch_size: 32
    grad_accum: 1
    optimizer: adam  # paper: Adam, lr 3e-4, batch 8
    lr: 0.0003
    weight_decay: 0.0
    betas: [0.9, 0.999]
    max_grad_norm: 1.0
    mixed_precision: "no"
    checkpoint_every: 100
    keep_checkpoints: 2
    log_every: 10
    seed: 0

train_interp:
  model:  # FILM; full sets FILM's published size (~34 M parameters)
    weights: ""  # safetensors with kw.models.film parameter names (a converted FILM checkpoint)
    pyramid_levels: 4
    fusion_pyramid_levels: 4
    specialized_levels: 2
    sub_levels: 3
    filters: 16
    flow_convs: [2, 2, 2]
    flow_filters: [16, 32, 32]
    ssim_weight: 0.2
  loop:
    steps: 500
    batch_size: 8
    grad_accum: 1
    optimizer: adam  # paper: Adam, lr 5e-5 (fine-tuning); from scratch here, so higher
    lr: 0.0005
    weight_decay: 0.0
    betas: [0.9, 0.999]
    max_grad_norm: 1.0
    mixed_precision: "no"
    checkpoint_every: 100
    keep_checkpoints: 2
    log_every: 10
    seed: 0

train_vae:
  model:  # AutoencoderKLCogVideoX; full: `pretrained` = the CogVideoX checkpoint folder (its vae/ is used frozen)
    pretrained: ""
    block_out_channels: [8, 16, 16, 32]
    latent_channels: 4
    layers_per_block: 1
    norm_num_groups: 4
    kl_weight: 1.0e-06
    clip_frames: 9
  loop:
    steps: 500
    batch_size: 4
    grad_accum: 1
    optimizer: adamw
    lr: 0.001
    weight_decay: 0.0
    betas: [0.9, 0.999]
    max_grad_norm: 1.0
    mixed_precision: "no"
    checkpoint_every: 50
    keep_checkpoints: 2
    log_every: 10
    seed: 0

train_generator:
  model:  # CogVideoXTransformer3DModel (image-to-video); full: `pretrained` = CogVideoX1.5-5B-I2V folder
    pretrained: ""
    text_encoder: minilm
    max_text_tokens: 32
    num_attention_heads: 4
    attention_head_dim: 32
    num_layers: 4
    time_embed_dim: 64
    patch_size: 2
    patch_size_t: 0
    ofs_embedding: false
    text_dropout: 0.1
    image_noise_mean: -3.0
    image_noise_std: 0.5
    gradient_checkpointing: false
  loop:
    steps: 4500
    batch_size: 8
    grad_accum: 1
    optimizer: adamw  # paper: AdamW, lr 2e-5, batch 1 (fine-tuning 5B); from scratch here, so higher
    lr: 0.0005
    weight_decay: 0.0001
    betas: [0.9, 0.95]
    max_grad_norm: 1.0
    mixed_precision: "no"
    checkpoint_every: 250
    keep_checkpoints: 2
    log_every: 10
    seed: 0
  latent_cache: memory  # memory | disk (kw.latent_cache: an HDF5 file beside the checkpoints, read per sample)

rollout:
  max_episodes: 0  # 0: every held-out episode
  batch_size: 8
  num_inference_steps: 20
  guidance_scale: 2.0
  warmup_batches: 1
  sample_videos: 4
  seed: 0
