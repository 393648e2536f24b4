# @package _global_
# tiny (the default): small models trained from scratch on the CPU in minutes, on the embedded dataset
# (robosuite demos: 202 episodes, about 10 minutes on 2 cores).
profile: tiny
simulate:
  backend: robosuite
  train_tasks: 9
  eval_tasks: 2
  demos_per_task: 18
  eval_demos_per_task: 5
  min_steps: 90
  max_steps: 400
prepare:
  height: 64
  width: 64
rollout:
  # No classifier-free guidance: on 8 held-out clips the default run's generator scored 14.65 dB at 1.0, 14.33 at
  # 2.0 and 13.83 at 4.0 (key frames vs truth; 20 steps); prompts of held-out tasks are unseen, and guidance
  # amplifies what the model reads into them. It also halves sampling (no unconditional pass).
  guidance_scale: 1.0
train_vae:
  model:
    # The per-frame patch VAE started from PCA (kw.generator.patch_vae): 4x4 pixels -> 16 numbers, 31 dB on
    # held-out key frames before training, where CogVideoX's 3D VAE at this size reached 21-23 dB after 4 minutes.
    kind: patch
    patch_size: 4
    latent_channels: 16
    mse_weight: 1.0
    clip_frames: 1
  loop:
    steps: 400
    batch_size: 16
train_generator:
  model:
    # 16x16x16 latents per key frame -> 4x4 tokens per 2 frames (144 tokens for 17 key frames). Each token holds
    # 512 latent numbers, more than the transformer's width (128): so it predicts x0 (v would have to carry the
    # noisy input through), and the residual from the repeated conditioning latent (the static scene is free).
    # Measured on 20 held-out clips after 800 steps: key frames 14.86 dB and first frame 29.4 dB with x0, 12.12
    # and 14.64 with v.
    patch_size: 4
    patch_size_t: 2
    image_conditioning: repeat
    residual: true
    prediction_type: sample
  loop:
    steps: 4000  # 2000 steps (11 min): keyworld 14.93 dB / SSIM 0.612, key frames 16.00; 4000 (16.5 min): 15.38 / 0.636, 16.69
