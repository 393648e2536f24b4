# @package _global_
# smoke: seconds, for tests and CI. Same code path as tiny and full, at toy sizes.
profile: smoke
simulate:
  backend: procedural
  train_tasks: 3
  eval_tasks: 1
  demos_per_task: 3
  eval_demos_per_task: 3
  image_size: 64
prepare:
  height: 32
  width: 32
  heldin_demos: 1
train_gap:
  model:
    hidden_sizes: [8, 16]
    depths: [1, 1]
    embedding_size: 8
    head_width: 32
  loop:
    steps: 6
    batch_size: 4
    checkpoint_every: 3
    log_every: 1
train_interp:
  model:
    pyramid_levels: 3
    fusion_pyramid_levels: 3
    specialized_levels: 1
    sub_levels: 2
    filters: 8
    flow_convs: [1, 1]
    flow_filters: [8, 8]
  loop:
    steps: 6
    batch_size: 4
    checkpoint_every: 3
    log_every: 1
train_vae:
  model:
    block_out_channels: [4, 8, 8]
    norm_num_groups: 4
  loop:
    steps: 4
    batch_size: 2
    checkpoint_every: 2
    log_every: 1
train_generator:
  model:
    num_attention_heads: 2
    attention_head_dim: 16
    num_layers: 1
    time_embed_dim: 16
    max_text_tokens: 16
  loop:
    steps: 4
    batch_size: 2
    checkpoint_every: 2
    log_every: 1
  latent_cache: disk  # the full profile's streaming path, at toy size
rollout:
  max_episodes: 5  # one per suite: the four held-out ones and the seen-task suite
  batch_size: 2
  num_inference_steps: 2
  warmup_batches: 0
report:
  videos_per_suite: 1
