# @package _global_
# full: the paper's scale on GPUs (CogVideoX1.5-5B-I2V at 768x1360). Point prepare at real LIBERO files or
# the simulator's output; models load from local weight directories (later stages). It starts the trainings and
# the rollout as the paper did, on 8 GPUs with ZeRO-2; one GPU: -S launch=lora_1gpu (docs/gpu.md).
defaults:
  - override /launch: zero2_8gpu
profile: full
simulate:
  backend: robosuite
  train_tasks: 9
  eval_tasks: 3  # every new goal (libero_goal) and new-object goal (libero_object)
  demos_per_task: 150  # as many training demos as 27 tasks of 50, each in its own arrangement
  eval_demos_per_task: 60
  min_steps: 90
  max_steps: 400
  workers: 16
prepare:
  height: 768
  width: 1360
train_gap:
  model:  # ResNet-50 (microsoft/resnet-50 saved with save_pretrained) from a local folder
    weights: weights/resnet-50
    hidden_sizes: [256, 512, 1024, 2048]
    depths: [3, 4, 6, 3]
    embedding_size: 64
    layer_type: bottleneck
    head_width: 512
    input_size: 224  # short side, as ResNet-50 was pretrained (768x1360 -> 224x397), with ImageNet's mean/std
    normalise: imagenet
  loop:  # the paper's appendix: 100 epochs of key-frame pairs
    steps: 0
    epochs: 100
    batch_size: 8
    mixed_precision: bf16
    checkpoint_every: 1000
train_interp:
  model:
    # FILM's published Style weights, converted: kw convert-film SRC weights/film/film_net_style.safetensors
    weights: weights/film/film_net_style.safetensors
    unit_range: true  # they were trained on [0, 1] images
    pyramid_levels: 7
    fusion_pyramid_levels: 5
    specialized_levels: 3
    sub_levels: 4
    filters: 64
    flow_convs: [3, 3, 3, 3]
    flow_filters: [32, 64, 128, 256]
  loop:  # the paper's appendix: 1 epoch of key-frame pairs (FILM diverged past one)
    steps: 0
    epochs: 1
    batch_size: 4
    lr: 0.00005
    mixed_precision: bf16
    checkpoint_every: 1000
train_vae:
  model:
    pretrained: weights/CogVideoX1.5-5B-I2V
train_generator:
  model:  # the checkpoint's transformer, T5 encoder and scheduler; 768x1360, patch_size_t 2, ofs embedding
    pretrained: weights/CogVideoX1.5-5B-I2V
    text_encoder: t5
    max_text_tokens: 226
    patch_size_t: 2
    ofs_embedding: true
    gradient_checkpointing: true
    # lora_rank is left to the launch set-up: 0 (full fine-tuning) under zero2_8gpu, 64 under lora_1gpu
    lora_base_dtype: bfloat16  # the frozen base under LoRA
  loop:  # the paper's appendix: 10 epochs of LIBERO-90's key-frame clips, batch 1 per GPU x 8
    steps: 0
    epochs: 10
    batch_size: 8
    lr: 0.00002
    betas: [0.9, 0.95]
    mixed_precision: bf16
    checkpoint_every: 500
  latent_cache: disk  # ~3 MB of latents per clip at 768x1360: streamed from disk, never all in memory
rollout:
  max_episodes: 0
  batch_size: 1
  num_inference_steps: 50
  guidance_scale: 6.0
  dtype: bfloat16  # as CogVideoX1.5 runs
  vae_tiling: true  # untiled, the 768x1360 decode alone needs ~48 GB (benchmarks/results/paper_scale.md)
  text_encoder_on_cpu: true  # T5-XXL (9.6 GB) stays in host memory: with it on the GPU, FILM gets a smaller chunk
  memory_gb: 40  # FILM's chunk sized for the paper's 40 GB A800
