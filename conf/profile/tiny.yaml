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
train_vae:
  model:  # 4x spatial compression with 16 latent channels (16x16x16 latents of a 64x64 frame): at 8x / 4 channels
    # the VAE alone capped anything through it near the static row (17.7 dB on key-frame clips)
    block_out_channels: [8, 16, 32]
    latent_channels: 16
train_generator:
  model:
    condition: repeat  # the conditioning latent in every latent frame: a small model copies the static scene
    patch_size: 4  # 16x16 latents -> 4x4 tokens per latent frame (the token count of the 8x VAE at patch 2)
