# @package _global_
# full_dry: the full profile's code path on a CPU in minutes (`make full-dry-run`, and a test in `make test`).
# Everything full sets, with widths cut down and 1-2 steps: CogVideoX1.5's layout (patch_size_t 2, ofs embedding,
# T5 text encoder, 226 text tokens, from a checkpoint folder), a ResNet of bottleneck blocks at 224 pixels with
# ImageNet normalisation, FILM at the full pyramid depth (7 levels, which pads 144 rows to 192) from converted
# weights, the disk latent cache; frames 144x256, the paper's 768x1360 aspect (16:9) scaled by 3/16. The weights
# under weights/dry/ are random, in the real layouts: `kw dry-weights` writes them from these params.
defaults:
  - full
  - override /launch: python  # one CPU process
  - _self_
profile: full_dry
simulate:
  backend: procedural  # the robosuite path is tested elsewhere; this run is about the models
  train_tasks: 2
  eval_tasks: 1
  demos_per_task: 2
  eval_demos_per_task: 2
  image_size: 128
  min_steps: 110
  max_steps: 160
  workers: 1
prepare:
  height: 144
  width: 256
train_gap:
  model:
    weights: weights/dry/resnet-50
    hidden_sizes: [8, 8, 16, 16]
    embedding_size: 8
    head_width: 16
  loop:  # epochs, as full gives them: 0.05 x 64 key-frame pairs / batch 2 = 2 steps
    steps: 0
    epochs: 0.05
    batch_size: 2
    checkpoint_every: 1
    mixed_precision: "no"
train_interp:
  model:
    weights: weights/dry/film/film_net_style.safetensors
    filters: 4
    flow_filters: [4, 4, 4, 4]
    flow_convs: [1, 1, 1, 1]
  loop:
    steps: 2
    epochs: 0
    batch_size: 2
    checkpoint_every: 1
    mixed_precision: "no"  # bf16 autocast is the GPU check's (benchmarks/gpu_check.sh)
    workers: 1  # a spawned DataLoader worker builds the samples
train_vae:
  model:
    pretrained: weights/dry/CogVideoX1.5-5B-I2V
    block_out_channels: [8, 8, 8, 8]
    latent_channels: 4
    norm_num_groups: 4
train_generator:
  model:
    pretrained: weights/dry/CogVideoX1.5-5B-I2V
    num_attention_heads: 2
    attention_head_dim: 16
    num_layers: 1
    time_embed_dim: 16
  loop:
    steps: 2
    epochs: 0
    batch_size: 2
    checkpoint_every: 1
    mixed_precision: "no"
rollout:
  max_episodes: 2
  num_inference_steps: 2
  dtype: float32  # bf16 on a CPU without bf16 units is ~30x slower; tiling and memory_gb stay as full sets them
report:
  videos_per_suite: 1
  scale: 1
